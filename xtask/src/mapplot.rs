//! A map picture (`map.png`): the map segments, the estimated trajectory, the odometry, the
//! reference (or the true walls of a simulated world), and the robot's covariance ellipses at
//! a few poses, on equal axes in metres. Drawn with plotters and the embedded font of
//! [`crate::plot`].

use std::path::Path;

use anyhow::{Result, anyhow};
use nalgebra::{Matrix2, SymmetricEigen, Vector2};
use plotters::prelude::*;
use segslam_geometry::Pose2;

use crate::plot::register_font;

/// What a map picture shows.
#[derive(Debug, Clone, Default)]
pub(crate) struct MapPicture {
    /// Title line.
    pub(crate) title: String,
    /// Second line (counts, errors).
    pub(crate) subtitle: String,
    /// The map's segments (world frame endpoints).
    pub(crate) segments: Vec<[Vector2<f64>; 2]>,
    /// The true walls (simulated worlds), drawn under the map in light grey.
    pub(crate) walls: Vec<[Vector2<f64>; 2]>,
    /// The estimated trajectory.
    pub(crate) estimate: Vec<Pose2>,
    /// The odometry (same frame as the estimate at the first scan).
    pub(crate) odometry: Vec<Pose2>,
    /// The reference trajectory (ground truth, corrected poses).
    pub(crate) reference: Vec<Pose2>,
    /// `(centre, x-y covariance)` of the robot at a few poses.
    pub(crate) ellipses: Vec<(Vector2<f64>, Matrix2<f64>)>,
    /// Half-axes of the ellipses in standard deviations.
    pub(crate) sigma: f64,
    /// Legend words for what the picture draws.
    pub(crate) labels: Labels,
}

/// Legend words: laser runs draw true walls and robot ellipses, point-landmark runs true
/// landmarks and landmark ellipses.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Labels {
    /// The light grey lines ([`MapPicture::walls`]).
    pub(crate) walls: &'static str,
    /// The red ellipses, before `, kσ`.
    pub(crate) ellipses: &'static str,
}

impl Default for Labels {
    /// [`Labels::LASER`].
    fn default() -> Self {
        Self::LASER
    }
}

impl Labels {
    /// Wall segments and the robot's covariance.
    pub(crate) const LASER: Self = Self { walls: "true walls", ellipses: "robot x-y covariance" };
    /// Point landmarks and their covariances.
    pub(crate) const LANDMARKS: Self =
        Self { walls: "true landmarks", ellipses: "landmark x-y covariance" };
}

const MAP: RGBColor = RGBColor(20, 20, 20);
const WALLS: RGBColor = RGBColor(200, 200, 200);
const ESTIMATE: RGBColor = RGBColor(0, 114, 178);
const ODOMETRY: RGBColor = RGBColor(230, 159, 0);
const REFERENCE: RGBColor = RGBColor(0, 158, 115);
const ELLIPSE: RGBColor = RGBColor(213, 40, 40);

fn ellipse(centre: &Vector2<f64>, cov: &Matrix2<f64>, k: f64) -> Vec<(f64, f64)> {
    let sym = 0.5 * (cov + cov.transpose());
    let eig = SymmetricEigen::new(sym);
    let a = eig.eigenvalues[0].max(0.0).sqrt() * k;
    let b = eig.eigenvalues[1].max(0.0).sqrt() * k;
    let (u, v) = (eig.eigenvectors.column(0), eig.eigenvectors.column(1));
    (0..=48)
        .map(|i| {
            let t = std::f64::consts::TAU * f64::from(i) / 48.0;
            let p = centre + u * (a * t.cos()) + v * (b * t.sin());
            (p.x, p.y)
        })
        .collect()
}

/// Splits a polyline into the runs whose points lie inside the bounds (so that a wildly
/// drifting odometry does not scribble outside the map).
fn runs_inside(poses: &[Pose2], lo: (f64, f64), hi: (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let inside = |p: &Pose2| p.x >= lo.0 && p.x <= hi.0 && p.y >= lo.1 && p.y <= hi.1;
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for p in poses {
        if p.is_finite() && inside(p) {
            run.push((p.x, p.y));
        } else if !run.is_empty() {
            runs.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

struct Bounds {
    lo: (f64, f64),
    hi: (f64, f64),
}

impl Bounds {
    fn new() -> Self {
        Self { lo: (f64::INFINITY, f64::INFINITY), hi: (f64::NEG_INFINITY, f64::NEG_INFINITY) }
    }

    fn add(&mut self, x: f64, y: f64) {
        if x.is_finite() && y.is_finite() {
            self.lo = (self.lo.0.min(x), self.lo.1.min(y));
            self.hi = (self.hi.0.max(x), self.hi.1.max(y));
        }
    }
}

impl MapPicture {
    /// The bounds of what is drawn (the map, the estimate, the reference, the walls), with a
    /// margin; the odometry is clipped to them.
    fn bounds(&self) -> ((f64, f64), (f64, f64)) {
        let mut b = Bounds::new();
        for s in self.segments.iter().chain(&self.walls) {
            b.add(s[0].x, s[0].y);
            b.add(s[1].x, s[1].y);
        }
        for p in self.estimate.iter().chain(&self.reference) {
            b.add(p.x, p.y);
        }
        if !b.lo.0.is_finite() {
            for p in &self.odometry {
                b.add(p.x, p.y);
            }
        }
        if !b.lo.0.is_finite() {
            return ((-1.0, -1.0), (1.0, 1.0));
        }
        let (lo, hi) = (b.lo, b.hi);
        let margin = 0.03 * (hi.0 - lo.0).max(hi.1 - lo.1).max(1.0);
        ((lo.0 - margin, lo.1 - margin), (hi.0 + margin, hi.1 + margin))
    }

    /// Writes the picture as PNG, about `width` pixels wide (the height follows the map's
    /// aspect ratio, within limits; the axes have equal scales).
    pub(crate) fn write_png(&self, path: &Path, width: u32) -> Result<()> {
        register_font()?;
        let (mut lo, mut hi) = self.bounds();
        let (left, bottom, top, margin) = (70u32, 50u32, 70u32, 20u32);
        let plot_w = f64::from(width - left - 2 * margin);
        let (dx, dy) = (hi.0 - lo.0, hi.1 - lo.1);
        let mut plot_h = plot_w * dy / dx;
        let (min_h, max_h) = (0.4 * plot_w, 1.6 * plot_w);
        // Keep equal scales: widen the range of the axis that would be squeezed.
        if plot_h < min_h {
            plot_h = min_h;
            let grow = (plot_h / plot_w * dx - dy) / 2.0;
            lo.1 -= grow;
            hi.1 += grow;
        } else if plot_h > max_h {
            plot_h = max_h;
            let grow = (dy * plot_w / plot_h - dx) / 2.0;
            lo.0 -= grow;
            hi.0 += grow;
        }
        let height = plot_h.round() as u32 + bottom + top + 2 * margin;
        let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let root =
            root.titled(&self.title, ("sans-serif", 22)).map_err(|e| anyhow!("title: {e}"))?;
        root.draw(&Text::new(
            self.subtitle.clone(),
            (i32::try_from(left).unwrap_or(70), 0),
            ("sans-serif", 15).into_font().color(&RGBColor(80, 80, 80)),
        ))
        .map_err(|e| anyhow!("subtitle: {e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .margin(margin)
            .margin_top(30)
            .x_label_area_size(bottom)
            .y_label_area_size(left)
            .build_cartesian_2d(lo.0..hi.0, lo.1..hi.1)
            .map_err(|e| anyhow!("chart: {e}"))?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .light_line_style(RGBColor(240, 240, 240))
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()
            .map_err(|e| anyhow!("mesh: {e}"))?;
        let line = |s: &[Vector2<f64>; 2]| vec![(s[0].x, s[0].y), (s[1].x, s[1].y)];
        let err = |e| anyhow!("drawing: {e}");
        if !self.walls.is_empty() {
            chart
                .draw_series(
                    self.walls.iter().map(|s| PathElement::new(line(s), WALLS.stroke_width(5))),
                )
                .map_err(err)?
                .label(self.labels.walls)
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], WALLS.stroke_width(5))
                });
        }
        if !self.reference.is_empty() {
            let pts: Vec<(f64, f64)> = self.reference.iter().map(|p| (p.x, p.y)).collect();
            chart
                .draw_series(std::iter::once(PathElement::new(pts, REFERENCE.stroke_width(2))))
                .map_err(err)?
                .label("reference")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], REFERENCE.stroke_width(2))
                });
        }
        let odo = runs_inside(&self.odometry, lo, hi);
        if !odo.is_empty() {
            chart
                .draw_series(odo.into_iter().map(|r| PathElement::new(r, ODOMETRY.stroke_width(1))))
                .map_err(err)?
                .label("odometry")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], ODOMETRY.stroke_width(2))
                });
        }
        let est: Vec<(f64, f64)> =
            self.estimate.iter().filter(|p| p.is_finite()).map(|p| (p.x, p.y)).collect();
        chart
            .draw_series(std::iter::once(PathElement::new(est, ESTIMATE.stroke_width(2))))
            .map_err(err)?
            .label("estimate")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], ESTIMATE.stroke_width(2)));
        if !self.segments.is_empty() {
            chart
                .draw_series(
                    self.segments.iter().map(|s| PathElement::new(line(s), MAP.stroke_width(2))),
                )
                .map_err(err)?
                .label(format!("map ({} segments)", self.segments.len()))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], MAP.stroke_width(2)));
        }
        if !self.ellipses.is_empty() {
            chart
                .draw_series(self.ellipses.iter().map(|(c, cov)| {
                    PathElement::new(ellipse(c, cov, self.sigma), ELLIPSE.stroke_width(2))
                }))
                .map_err(err)?
                .label(format!("{}, {}σ", self.labels.ellipses, self.sigma))
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], ELLIPSE.stroke_width(2))
                });
        }
        if let Some(start) = self.estimate.first() {
            chart
                .draw_series(std::iter::once(Circle::new((start.x, start.y), 5, ESTIMATE.filled())))
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(|e| anyhow!("legend: {e}"))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipses_have_the_covariance_axes() {
        let cov = Matrix2::new(4.0, 0.0, 0.0, 1.0);
        let pts = ellipse(&Vector2::new(1.0, 2.0), &cov, 3.0);
        let max_x = pts.iter().map(|p| p.0 - 1.0).fold(f64::MIN, f64::max);
        let max_y = pts.iter().map(|p| p.1 - 2.0).fold(f64::MIN, f64::max);
        assert!((max_x - 6.0).abs() < 1e-9 && (max_y - 3.0).abs() < 0.01, "{max_x} {max_y}");
    }

    #[test]
    fn odometry_outside_the_bounds_is_cut_into_runs() {
        let poses: Vec<Pose2> =
            [0.0, 1.0, 50.0, 2.0, 3.0].iter().map(|&x| Pose2::new(x, 0.0, 0.0)).collect();
        let runs = runs_inside(&poses, (-1.0, -1.0), (10.0, 1.0));
        assert_eq!(runs.len(), 2);
        assert_eq!(runs[0].len(), 2);
    }
}
