//! The `zlik data inspect` figure: xy paths of a few trials per class (each rotated to
//! start at the origin heading +x, so drift shows as bending), and per-class signature
//! bars.
use super::{draw_err, ensure_font};
use crate::data::inspect::ClassStats;
use crate::data::pose::{delta, rollout};
use crate::data::schema::DamageClass;
use crate::data::shard::TrialData;
use crate::error::Result;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

fn color(c: DamageClass) -> RGBColor {
    match c {
        DamageClass::None => RGBColor(40, 40, 40),
        DamageClass::TirePuncture => RGBColor(31, 119, 180),
        DamageClass::TireSuspension => RGBColor(255, 127, 14),
        DamageClass::MultiTireSuspension => RGBColor(44, 160, 44),
        DamageClass::BrokenAxle => RGBColor(214, 39, 40),
        DamageClass::Fall => RGBColor(148, 103, 189),
        DamageClass::Unknown => RGBColor(127, 127, 127),
    }
}

/// Path of a trial re-anchored at the origin with heading 0 (same deltas, new start).
fn anchored(t: &TrialData) -> Vec<(f64, f64)> {
    let ds: Vec<_> = t.poses.windows(2).map(|w| delta(&w[0], &w[1])).collect();
    rollout(&[0.0; 6], &ds).iter().map(|p| (p[0], p[1])).collect()
}

pub fn draw(
    path: &Path,
    title: &str,
    trials: &[TrialData],
    stats: &BTreeMap<DamageClass, ClassStats>,
) -> Result<()> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (1500, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
    let (left, right) = root.split_horizontally(700);

    let per_class = 6;
    let mut paths: Vec<(DamageClass, Vec<(f64, f64)>)> = Vec::new();
    for c in DamageClass::ALL {
        paths.extend(
            trials.iter().filter(|t| t.meta.damage_class == c).take(per_class).map(|t| (c, anchored(t))),
        );
    }
    let r =
        paths.iter().flat_map(|(_, p)| p.iter().map(|q| q.0.abs().max(q.1.abs()))).fold(1.0, f64::max) * 1.05;
    let mut chart = ChartBuilder::on(&left)
        .caption("xy paths, each from (0,0) heading +x", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(45)
        .build_cartesian_2d(-r..r, -r..r)
        .map_err(draw_err)?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(draw_err)?;
    let mut labelled = std::collections::HashSet::new();
    for (c, p) in &paths {
        let s = chart
            .draw_series(LineSeries::new(p.iter().copied(), color(*c).stroke_width(1)))
            .map_err(draw_err)?;
        if labelled.insert(*c) {
            let col = color(*c);
            s.label(c.name())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(3)));
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)?;

    // Four signature panels, one bar per class.
    let panels = right.split_evenly((2, 2));
    type Metric = (&'static str, fn(&ClassStats) -> f64);
    let metrics: [Metric; 4] = [
        ("speed-tracking error (m/s)", |s| s.speed_error),
        ("mean |roll| (deg)", |s| s.mean_abs_roll_deg),
        ("mean |pitch| (deg)", |s| s.mean_abs_pitch_deg),
        ("|yaw drift| driving straight (deg/s)", |s| s.abs_yaw_drift_dps),
    ];
    let classes: Vec<DamageClass> = stats.keys().copied().collect();
    for (area, (name, f)) in panels.iter().zip(metrics) {
        let top = stats.values().map(f).fold(0.0, f64::max).max(1e-3) * 1.15;
        let mut ch = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(20)
            .y_label_area_size(40)
            .build_cartesian_2d(0.0..classes.len() as f64, 0.0..top)
            .map_err(draw_err)?;
        ch.configure_mesh().disable_x_mesh().x_labels(0).draw().map_err(draw_err)?;
        ch.draw_series(classes.iter().enumerate().map(|(i, c)| {
            let v = f(&stats[c]);
            Rectangle::new([(i as f64 + 0.15, 0.0), (i as f64 + 0.85, v)], color(*c).filled())
        }))
        .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)?;
    Ok(())
}
