//! The first stage: range validity (each rejected beam labelled with its reason), ordering by
//! angle, duplicates, the 360° seam, and the adaptive breakpoints (Borges & Aldon 2004) that cut
//! the points into clusters.

use std::f64::consts::TAU;

use nalgebra::Vector2;
use segslam_geometry::LaserScan;

use super::work::Work;
use super::{BeamLabel, BeamRejection, Extractor, ScanDiagnostics};

/// A scan covers the full circle when the angular gap between its last and first beams is at
/// most this many mean beam increments.
const FULL_CIRCLE_GAPS: f64 = 1.5;
/// Two points closer than this (m, relative to `1 + range`) are the same point.
const DUPLICATE_TOLERANCE: f64 = 1e-9;

impl Extractor {
    /// Classifies the beams, orders the valid points by angle, drops duplicates, finds the
    /// breakpoints and the 360° seam.
    pub(super) fn prepare(&self, scan: &LaserScan, diag: &mut ScanDiagnostics) -> Work {
        let n = scan.ranges.len();
        let trusted = self.config.max_range.unwrap_or(f64::INFINITY);
        let mut status: Vec<Option<BeamRejection>> = scan
            .ranges
            .iter()
            .map(|&r| {
                if r.is_nan() {
                    Some(BeamRejection::NotANumber)
                } else if r == f64::INFINITY || r >= scan.range_max {
                    Some(BeamRejection::NoReturn)
                } else if r <= 0.0 || r < scan.range_min {
                    Some(BeamRejection::TooClose)
                } else if r > trusted {
                    Some(BeamRejection::BeyondTrustedRange)
                } else {
                    None
                }
            })
            .collect();
        let mut order: Vec<usize> = (0..n).collect();
        let sorted = scan.angles.windows(2).all(|w| w[0] <= w[1]);
        if !sorted {
            order.sort_by(|&a, &b| scan.angles[a].total_cmp(&scan.angles[b]));
        }
        let directions = beam_directions(&scan.angles, sorted);
        let mut work = Work::with_capacity(n);
        let mut no_return_since_last = false;
        let mut no_return_before_first = false;
        let mut gaps = Vec::with_capacity(n);
        for &i in &order {
            if let Some(reason) = status[i] {
                if reason == BeamRejection::NoReturn {
                    if work.p.is_empty() {
                        no_return_before_first = true;
                    }
                    no_return_since_last = true;
                }
                continue;
            }
            let (r, a) = (scan.ranges[i], scan.angles[i]);
            let b = directions[i];
            let p = b * r;
            if let Some(q) = work.p.last()
                && (p - q).norm() <= DUPLICATE_TOLERANCE * (1.0 + r)
            {
                status[i] = Some(BeamRejection::Duplicate);
                continue;
            }
            work.beam.push(i);
            work.p.push(p);
            work.b.push(b);
            work.r.push(r);
            work.phi.push(a);
            gaps.push(no_return_since_last);
            no_return_since_last = false;
        }
        // Valid beams get their piece's label in `emit`; every valid point is in one piece.
        diag.labels = status
            .iter()
            .map(|s| BeamLabel::Rejected(s.unwrap_or(BeamRejection::Malformed)))
            .collect();
        for reason in status.iter().flatten() {
            diag.rejected_beams.count(*reason);
        }
        let m = work.len();
        work.brk = vec![false; m];
        if m == 0 {
            return work;
        }
        let mut geometry = BreakpointGeometry::new(self.config.breakpoint_lambda);
        let breaks: Vec<bool> = (1..m)
            .map(|k| {
                let ratio = geometry.ratio(work.phi[k] - work.phi[k - 1]);
                self.is_breakpoint(&work, k - 1, k, ratio, gaps[k])
            })
            .collect();
        work.brk[1..].copy_from_slice(&breaks);
        // The seam of a full-circle scan: the last and first beams are neighbours.
        let (first, last) = (scan.angles[order[0]], scan.angles[order[n - 1]]);
        let span = last - first;
        let increment = if n > 1 { span / (n - 1) as f64 } else { 0.0 };
        diag.full_circle = n >= 3 && increment > 0.0 && TAU - span <= FULL_CIRCLE_GAPS * increment;
        work.brk[0] = true;
        if diag.full_circle && m >= 2 {
            let wrap_gap = (work.phi[0] + TAU - work.phi[m - 1]).abs();
            let no_return = no_return_since_last || no_return_before_first;
            let ratio = geometry.ratio(wrap_gap);
            let wrap_break = self.is_breakpoint(&work, m - 1, 0, ratio, no_return);
            if !wrap_break {
                match (1..m).find(|&k| work.brk[k]) {
                    Some(k) => {
                        // Start at a breakpoint, so that the cluster across the seam is whole.
                        work.brk[0] = false;
                        work.rotate_left(k);
                    }
                    None => diag.closed_contour = true,
                }
            }
        }
        work.build_prefix();
        work
    }

    /// Whether points `a` and `b` (consecutive) belong to different clusters: the adaptive
    /// breakpoint detector of Borges & Aldon (2004), `D_max = r_a sin Δφ / sin(λ − Δφ) + k σ`
    /// (`ratio` is `sin Δφ / sin(λ − Δφ)`, infinite for `Δφ ≥ λ`), plus the hard gap and
    /// no-return rules.
    fn is_breakpoint(&self, w: &Work, a: usize, b: usize, ratio: f64, no_return: bool) -> bool {
        let c = &self.config;
        if no_return && c.break_on_no_return {
            return true;
        }
        let d = (w.p[b] - w.p[a]).norm();
        if d > c.max_gap || !ratio.is_finite() {
            return true;
        }
        d > w.r[a] * ratio + c.breakpoint_sigmas * self.spacing_sigma(w.r[a])
    }

    /// The noise margin unit of the breakpoint detector at range `r`: `σ_r` (Borges & Aldon),
    /// plus the spread that bearing errors give the spacing of consecutive points on a wall
    /// at the detector's limit incidence `λ` (a point slides along its beam by `r δφ cot β`,
    /// and two points differ by `√2` of that).
    #[inline]
    fn spacing_sigma(&self, r: f64) -> f64 {
        if self.spacing_slide == 0.0 {
            return self.config.range_sigma;
        }
        let slide = r * self.spacing_slide;
        (self.config.range_sigma * self.config.range_sigma + slide * slide).sqrt()
    }
}

/// Unit direction of every beam. For uniformly spaced sorted angles (every driver's scans)
/// the directions are rotated one increment at a time, re-seeded with an exact `sin_cos`
/// every 32 beams (error below 1e-14), instead of one `sin_cos` per beam.
fn beam_directions(angles: &[f64], sorted: bool) -> Vec<Vector2<f64>> {
    const RESEED: usize = 32;
    let n = angles.len();
    let exact = |a: f64| {
        let (s, c) = a.sin_cos();
        Vector2::new(c, s)
    };
    let uniform = sorted && n >= 3 && {
        let inc = (angles[n - 1] - angles[0]) / (n - 1) as f64;
        let tol = 1e-12 * (1.0 + angles[0].abs().max(angles[n - 1].abs()));
        angles.iter().enumerate().all(|(i, a)| (a - (angles[0] + i as f64 * inc)).abs() <= tol)
    };
    if !uniform {
        return angles.iter().map(|a| exact(*a)).collect();
    }
    let inc = (angles[n - 1] - angles[0]) / (n - 1) as f64;
    let (si, ci) = inc.sin_cos();
    let mut out = Vec::with_capacity(n);
    let mut d = exact(angles[0]);
    for (i, a) in angles.iter().enumerate() {
        if i % RESEED == 0 {
            d = exact(*a);
        }
        out.push(d);
        d = Vector2::new(ci * d.x - si * d.y, si * d.x + ci * d.y);
    }
    out
}

/// `sin Δφ / sin(λ − Δφ)` of the breakpoint detector, cached for the last `Δφ` (uniform
/// scans have one, up to rounding).
struct BreakpointGeometry {
    lambda: f64,
    last: f64,
    ratio: f64,
}

impl BreakpointGeometry {
    fn new(lambda: f64) -> Self {
        Self { lambda, last: f64::NAN, ratio: f64::NAN }
    }

    #[inline]
    fn ratio(&mut self, dphi: f64) -> f64 {
        let dphi = dphi.abs();
        // Increments of a uniform scan differ in their last bits only.
        let hit = (dphi - self.last).abs() <= 1e-12; // false while `last` is NaN
        if !hit {
            self.last = dphi;
            self.ratio = if dphi >= self.lambda {
                f64::INFINITY
            } else {
                dphi.sin() / (self.lambda - dphi).sin()
            };
        }
        self.ratio
    }
}

/// The clusters `(start, end)` of a processing order whose breakpoints are `brk`.
pub(super) fn clusters_of(brk: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (k, _) in brk.iter().enumerate().skip(1).filter(|(_, b)| **b) {
        out.push((start, k));
        start = k;
    }
    if !brk.is_empty() {
        out.push((start, brk.len()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clusters_cover_the_order() {
        assert_eq!(clusters_of(&[true, false, false, true, false]), vec![(0, 3), (3, 5)]);
        assert_eq!(clusters_of(&[true]), vec![(0, 1)]);
        assert!(clusters_of(&[]).is_empty());
    }
}
