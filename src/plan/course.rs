//! Reference courses for closed-loop driving: a polyline in the world's x-y plane and a
//! target speed. Built-in shapes: a straight, a 90° corner at speed, a lane change, a
//! slalom and a figure-eight, each starting at the origin heading +x.
use crate::error::{Error, Result};
use std::f64::consts::PI;

#[derive(Clone, Debug)]
pub struct Course {
    pub name: String,
    /// Points about `SPACING` apart.
    pub points: Vec<[f64; 2]>,
    /// Target speed along the course (m/s).
    pub speed: f64,
    /// Arc length at each point.
    arc: Vec<f64>,
}

/// Distance between consecutive course points (m).
const SPACING: f64 = 0.5;

pub const NAMES: [&str; 5] = ["straight", "corner", "lane-change", "slalom", "figure-eight"];

impl Course {
    pub fn new(name: &str, points: Vec<[f64; 2]>, speed: f64) -> Result<Self> {
        if points.len() < 2
            || points.iter().flatten().any(|x| !x.is_finite())
            || speed.is_nan()
            || speed <= 0.0
        {
            return Err(Error::Input {
                op: "course",
                problem: format!("{name}: needs >= 2 finite points and a speed > 0"),
            });
        }
        let mut arc = vec![0.0];
        for w in points.windows(2) {
            let last = arc.last().copied().unwrap_or(0.0);
            arc.push(last + ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt());
        }
        Ok(Self { name: name.into(), points, speed, arc })
    }

    /// A built-in course (`NAMES`) for a car of wheelbase `scale` × 2.9 m: lengths scale
    /// with the car, so the 1/10-scale robot gets a 1/10-scale course.
    pub fn builtin(name: &str, speed: f64, scale: f64) -> Result<Self> {
        let pts: Vec<[f64; 2]> = match name {
            "straight" => line([0.0, 0.0], [60.0, 0.0]),
            "corner" => {
                // 30 m straight, a quarter circle of radius 15 m to the left, 30 m north.
                let mut p = line([0.0, 0.0], [30.0, 0.0]);
                p.extend(arc([30.0, 15.0], 15.0, -PI / 2.0, 0.0));
                p.extend(line([45.0, 15.0], [45.0, 45.0]));
                p
            }
            "lane-change" => (0..=160)
                .map(|i| {
                    let x = i as f64 * SPACING;
                    // A 3.5 m lane change over 25 m (a smooth step), starting at x = 25 m.
                    let s = ((x - 25.0) / 25.0).clamp(0.0, 1.0);
                    [x, 3.5 * (3.0 * s * s - 2.0 * s * s * s)]
                })
                .collect(),
            "slalom" => (0..=160)
                .map(|i| i as f64 * SPACING)
                .map(|x| [x, 2.5 * (2.0 * PI * x / 25.0).sin()])
                .collect(),
            "figure-eight" => {
                // Two circles of radius 12 m touching at the origin (a lemniscate-like 8).
                let n = (2.0 * PI * 12.0 / SPACING) as usize;
                let mut p: Vec<[f64; 2]> = (0..=n)
                    .map(|i| 2.0 * PI * i as f64 / n as f64)
                    .map(|a| [12.0 * a.sin(), 12.0 - 12.0 * a.cos()])
                    .collect();
                p.extend(
                    (1..=n)
                        .map(|i| 2.0 * PI * i as f64 / n as f64)
                        .map(|a| [12.0 * a.sin(), -12.0 + 12.0 * a.cos()]),
                );
                p
            }
            other => {
                return Err(Error::NotFound(format!("course {other:?}: built in are {}", NAMES.join(", "))))
            }
        };
        let pts = pts.into_iter().map(|[x, y]| [x * scale, y * scale]).collect();
        Course::new(name, pts, speed)
    }

    /// The tightest turn radius along the course (m; through each three consecutive
    /// points 2 m apart), ∞ for a straight.
    pub fn min_radius(&self) -> f64 {
        let step = (2.0 / SPACING).round().max(1.0) as usize;
        (step..self.points.len().saturating_sub(step))
            .map(|i| self.radius_at(i, step))
            .fold(f64::INFINITY, f64::min)
    }

    /// Arc length (m) where the first demanding section begins: the first point where the
    /// course turns tighter than a 100 m radius (a corner, a lane change); `None` for a
    /// straight.
    pub fn demanding_from_m(&self) -> Option<f64> {
        let step = (2.0 / SPACING).round().max(1.0) as usize;
        (step..self.points.len().saturating_sub(step))
            .find(|&i| self.radius_at(i, step) < 100.0)
            .map(|i| self.arc[i])
    }

    /// Radius of the circle through the points `step` before and after point `i`.
    fn radius_at(&self, i: usize, step: usize) -> f64 {
        let (a, b, c) = (self.points[i - step], self.points[i], self.points[i + step]);
        let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        let (ab, bc, ca) = (
            (b[0] - a[0]).hypot(b[1] - a[1]),
            (c[0] - b[0]).hypot(c[1] - b[1]),
            (a[0] - c[0]).hypot(a[1] - c[1]),
        );
        if cross.abs() > 1e-12 {
            ab * bc * ca / (2.0 * cross.abs())
        } else {
            f64::INFINITY
        }
    }

    /// Course length (m).
    pub fn length(&self) -> f64 {
        self.arc.last().copied().unwrap_or(0.0)
    }

    /// (distance to the course, arc length of the nearest point).
    pub fn nearest(&self, x: f64, y: f64) -> (f64, f64) {
        let mut best = (f64::INFINITY, 0.0);
        for (i, w) in self.points.windows(2).enumerate() {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let s =
                if len2 > 0.0 { (((x - a[0]) * dx + (y - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
            let (px, py) = (a[0] + s * dx, a[1] + s * dy);
            let d = ((x - px).powi(2) + (y - py).powi(2)).sqrt();
            if d < best.0 {
                best = (d, self.arc[i] + s * (self.arc[i + 1] - self.arc[i]));
            }
        }
        best
    }

    /// The course point at arc length `s` (clamped to the course).
    pub fn point_at(&self, s: f64) -> [f64; 2] {
        let i = self.arc.partition_point(|&a| a <= s).clamp(1, self.points.len() - 1);
        let (a, b) = (self.points[i - 1], self.points[i]);
        let span = self.arc[i] - self.arc[i - 1];
        let f = if span > 0.0 { ((s - self.arc[i - 1]) / span).clamp(0.0, 1.0) } else { 0.0 };
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
    }

    pub fn distance(&self, x: f64, y: f64) -> f64 {
        self.nearest(x, y).0
    }

    /// (distance driven so far, cross-track error) at each point of a driven x-y path:
    /// distance along the path, not the course, so it only grows (a figure-eight's
    /// crossing would make the nearest course point jump).
    pub fn cte_along(&self, path: &[[f32; 2]]) -> Vec<(f64, f64)> {
        let mut driven = 0.0;
        path.iter()
            .enumerate()
            .map(|(i, p)| {
                if let Some(q) = i.checked_sub(1).map(|j| path[j]) {
                    driven += ((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64);
                }
                (driven, self.distance(p[0] as f64, p[1] as f64))
            })
            .collect()
    }
}

fn line(a: [f64; 2], b: [f64; 2]) -> Vec<[f64; 2]> {
    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let n = (len / SPACING).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| i as f64 / n as f64)
        .map(|s| [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])])
        .collect()
}

fn arc(c: [f64; 2], r: f64, from: f64, to: f64) -> Vec<[f64; 2]> {
    let n = ((to - from).abs() * r / SPACING).ceil().max(1.0) as usize;
    (1..=n)
        .map(|i| from + (to - from) * i as f64 / n as f64)
        .map(|a| [c[0] + r * a.cos(), c[1] + r * a.sin()])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn courses_are_continuous_and_distances_are_perpendicular() {
        for name in NAMES {
            let c = Course::builtin(name, 8.0, 1.0).unwrap();
            let gap =
                c.points.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).fold(0.0, f64::max);
            assert!(gap < 0.6, "{name}: a gap of {gap} m");
            assert_eq!(c.points[0], [0.0, 0.0], "{name} starts at the origin");
        }
        let s = Course::builtin("straight", 8.0, 1.0).unwrap();
        let (d, at) = s.nearest(10.0, 2.0);
        assert!((d - 2.0).abs() < 1e-9 && (at - 10.0).abs() < 1e-9, "{d} {at}");
        assert!((s.length() - 60.0).abs() < 1e-9);
        assert_eq!(s.point_at(12.25), [12.25, 0.0]);
        assert_eq!(s.point_at(99.0), [60.0, 0.0], "clamped to the end");
        let along = s.cte_along(&[[0.0, 0.5], [3.0, 0.5], [3.0, -3.5]]);
        assert_eq!(along, vec![(0.0, 0.5), (3.0, 0.5), (7.0, 3.5)]);
        let c = Course::builtin("corner", 8.0, 1.0).unwrap();
        assert!(c.distance(45.0, 40.0) < 1e-9, "the exit straight runs north at x = 45");
        assert!(Course::builtin("moon", 8.0, 1.0).unwrap_err().to_string().contains("figure-eight"));
        assert!((c.min_radius() - 15.0).abs() < 0.5, "the corner's radius: {}", c.min_radius());
        assert_eq!(s.min_radius(), f64::INFINITY);
    }
}
