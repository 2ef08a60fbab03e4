//! Total-least-squares line fits from running sums, and the first-order covariance of the
//! fitted line's SPMap perturbation `(dy, dθ)` propagated from per-beam range and bearing noise.
//!
//! ## The covariance
//!
//! Points `q_i = r_i (cos φ_i, sin φ_i)` with independent range and bearing errors
//! `σ_r`, `σ_φ`. The TLS line passes through the centroid `c` with direction `u` (the principal
//! axis of the scatter matrix), normal `n`; `t_i = (q_i − c)·u`. To first order only the
//! normal component `e_i = n·δq_i` of each point's error moves the line (motion along the line
//! is second order), with variance
//!
//! ```text
//! v_i = σ_r² (n·b_i)² + r_i² σ_φ² (n·b⊥_i)²,     b_i = (cos φ_i, sin φ_i), b⊥_i = (−sin φ_i, cos φ_i)
//! ```
//!
//! and the fit's perturbation in the frame C at the centroid (x along `u`) is
//! `δy = (1/n) Σ e_i`, `δθ = Σ t_i e_i / Σ t_i²` (the perturbation of the principal axis:
//! `δu = (nᵀ δM u)/(λ₁ − λ₂) n` with `nᵀ δM u = Σ t_i e_i`, `λ₁ = Σ t_i²`, `λ₂ = 0`). So
//!
//! ```text
//! P_C = [[ Σ v_i / n²,           Σ t_i v_i / (n Σ t_i²) ],
//!        [ Σ t_i v_i / (n Σ t_i²), Σ t_i² v_i / (Σ t_i²)² ]]
//! ```
//!
//! The observation's frame E is C slid along the line to the middle of the extent, `t_m`; its
//! covariance is `P_E = J P_C Jᵀ` with `J = FeatureKind::Segment.self_binding((t_m, 0, 0)) =
//! [[1, t_m], [0, 1]]`: the offset variance grows with the distance from the centroid. The test
//! `covariance_matches_finite_differences_of_the_fit` checks `P_C` against a numerical
//! Jacobian of the whole fit, and the calibration test checks `P_E` against simulated walls.
//!
//! ## The angle bias
//!
//! A range error moves a point along its beam, so its errors along the line (`a_i = u·δq_i`)
//! and across it (`e_i`) are correlated: `E[a_i e_i] = uᵀ C_i n`. The off-diagonal scatter
//! `Σ (t_i + a_i) e_i` that turns the principal axis then has the non-zero mean
//! `(1 − 1/n) Σ uᵀ C_i n`, and the TLS angle is biased by
//!
//! ```text
//! b_θ = (1 − 1/n) Σ uᵀ C_i n / Σ t_i²
//! ```
//!
//! which is a sizeable fraction of `σ_θ` for dense scans of walls seen at a slant (the ratio is
//! about `√(12 n) σ_r cos β / L` at incidence `β`). The extraction subtracts it;
//! `angle_bias_correction_removes_the_slant_bias` checks it by Monte Carlo.

use nalgebra::{Matrix2, Vector2};

/// Running sums of points relative to a reference point `o`:
/// `(n, Σx, Σy, Σx², Σxy, Σy²)` of `q − o`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Moments {
    pub(crate) n: f64,
    pub(crate) sx: f64,
    pub(crate) sy: f64,
    pub(crate) sxx: f64,
    pub(crate) sxy: f64,
    pub(crate) syy: f64,
}

impl Moments {
    #[inline]
    pub(crate) fn of_point(d: &Vector2<f64>) -> Self {
        Self { n: 1.0, sx: d.x, sy: d.y, sxx: d.x * d.x, sxy: d.x * d.y, syy: d.y * d.y }
    }

    #[inline]
    pub(crate) fn add(&self, o: &Self) -> Self {
        Self {
            n: self.n + o.n,
            sx: self.sx + o.sx,
            sy: self.sy + o.sy,
            sxx: self.sxx + o.sxx,
            sxy: self.sxy + o.sxy,
            syy: self.syy + o.syy,
        }
    }

    /// The TLS residual sum of squares (the scatter across the best line) without forming
    /// the line: no trigonometry, for the split's search over cut points.
    #[inline]
    pub(crate) fn across(&self) -> f64 {
        if self.n < 1.5 {
            return 0.0;
        }
        let (mx, my) = (self.sx / self.n, self.sy / self.n);
        let cxx = (self.sxx - self.sx * mx).max(0.0);
        let cyy = (self.syy - self.sy * my).max(0.0);
        let cxy = self.sxy - self.sx * my;
        let half_diff = 0.5 * (cxx - cyy);
        (0.5 * (cxx + cyy) - (half_diff * half_diff + cxy * cxy).sqrt()).max(0.0)
    }

    #[inline]
    pub(crate) fn sub(&self, o: &Self) -> Self {
        Self {
            n: self.n - o.n,
            sx: self.sx - o.sx,
            sy: self.sy - o.sy,
            sxx: self.sxx - o.sxx,
            sxy: self.sxy - o.sxy,
            syy: self.syy - o.syy,
        }
    }
}

/// A TLS line: centroid, unit direction, unit normal (direction turned by +90°), and the
/// scatter along the line (`Σ t²`) and across it (the residual sum of squares).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LineFit {
    pub(crate) centroid: Vector2<f64>,
    pub(crate) direction: Vector2<f64>,
    pub(crate) normal: Vector2<f64>,
    /// `Σ t_i²` (m²).
    pub(crate) along: f64,
    /// `Σ e_i²` (m²).
    pub(crate) across: f64,
    pub(crate) n: usize,
}

impl LineFit {
    /// The TLS fit of points whose sums relative to `origin` are `m` (at least two points).
    /// `None` when the points do not determine a direction.
    pub(crate) fn from_moments(m: &Moments, origin: &Vector2<f64>) -> Option<Self> {
        if m.n < 1.5 {
            return None;
        }
        let (mx, my) = (m.sx / m.n, m.sy / m.n);
        let cxx = (m.sxx - m.sx * mx).max(0.0);
        let cyy = (m.syy - m.sy * my).max(0.0);
        let cxy = m.sxy - m.sx * my;
        let half_diff = 0.5 * (cxx - cyy);
        let root = (half_diff * half_diff + cxy * cxy).sqrt();
        let mean = 0.5 * (cxx + cyy);
        let along = mean + root;
        let across = (mean - root).max(0.0);
        if !(along.is_finite() && along > 1e-18) {
            return None;
        }
        // Principal axis angle: 0.5 atan2(2 cxy, cxx − cyy); no division by tan or sin.
        let phi = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
        let (s, c) = phi.sin_cos();
        Some(Self {
            centroid: origin + Vector2::new(mx, my),
            direction: Vector2::new(c, s),
            normal: Vector2::new(-s, c),
            along,
            across,
            n: m.n.round() as usize,
        })
    }

    /// The same line directed so that the sensor, at the origin of the points' frame, is on
    /// its left (on the normal's side): a wall's face is seen from the free space in front of
    /// it, so every segment of one face gets the same direction, whatever the order of the
    /// points, and the two faces of a wall get opposite ones
    /// (`EkfConfig::one_sided_segments` of the estimators). A line through the sensor (seen
    /// edge on, no side) falls back to [`oriented`](Self::oriented) `towards`.
    pub(crate) fn facing_sensor(self, towards: &Vector2<f64>) -> Self {
        let side = -self.centroid.dot(&self.normal);
        if side.is_finite() && side.abs() > 1e-12 * (1.0 + self.centroid.norm()) {
            if side < 0.0 { self.reversed() } else { self }
        } else {
            self.oriented(towards)
        }
    }

    /// The same line with its direction reversed.
    fn reversed(mut self) -> Self {
        self.direction = -self.direction;
        self.normal = -self.normal;
        self
    }

    /// The same line with its direction reversed if it points against `towards`.
    pub(crate) fn oriented(self, towards: &Vector2<f64>) -> Self {
        if self.direction.dot(towards) < 0.0 { self.reversed() } else { self }
    }

    /// Signed distance of `p` from the line (positive on the normal's side).
    #[inline]
    pub(crate) fn offset_of(&self, p: &Vector2<f64>) -> f64 {
        (p - self.centroid).dot(&self.normal)
    }

    /// Coordinate of `p` along the line from the centroid.
    #[inline]
    pub(crate) fn coordinate_of(&self, p: &Vector2<f64>) -> f64 {
        (p - self.centroid).dot(&self.direction)
    }

    /// The same line turned by `delta` (rad) about its centroid.
    pub(crate) fn rotated(mut self, delta: f64) -> Self {
        let (s, c) = delta.sin_cos();
        let d = self.direction;
        self.direction = Vector2::new(c * d.x - s * d.y, s * d.x + c * d.y);
        self.normal = Vector2::new(-self.direction.y, self.direction.x);
        self
    }

    /// Angle of the direction (rad).
    #[inline]
    pub(crate) fn angle(&self) -> f64 {
        self.direction.y.atan2(self.direction.x)
    }
}

/// What one pass over a piece's points gives: the covariance at the centroid frame, the
/// angle bias and the residuals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FitStatistics {
    /// Covariance of `(dy, dθ)` of the frame at the centroid, x along the fit's direction.
    pub(crate) cov_at_centroid: Matrix2<f64>,
    /// Root mean square distance of the points from the line (m).
    pub(crate) rms: f64,
    /// Expected error of the TLS angle (second order, rad): subtract it from the fit's angle.
    pub(crate) angle_bias: f64,
    /// `Σ e_i² / v_i`: the residuals normalised by their variances (χ² with `n − 2` dof for
    /// points on a line).
    pub(crate) residual_chi2: f64,
}

/// Per-beam noise: range and bearing standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BeamNoise {
    pub(crate) range_var: f64,
    pub(crate) bearing_var: f64,
}

impl BeamNoise {
    /// Variance of the error of a point (unit beam direction `b`, range `r`) across a line of
    /// normal `n`.
    #[inline]
    pub(crate) fn across_variance(&self, b: &Vector2<f64>, r: f64, n: &Vector2<f64>) -> f64 {
        let nb = n.dot(b);
        let nb_perp = n.y * b.x - n.x * b.y;
        self.range_var * nb * nb + r * r * self.bearing_var * nb_perp * nb_perp
    }

    /// Covariance of the error of a point along a line (direction `u`) with its error across
    /// it (normal `n`): `uᵀ C n`. Range noise moves a point along its beam, so at grazing
    /// incidence the two are strongly correlated, which biases the TLS angle at second order.
    #[inline]
    pub(crate) fn along_across_covariance(
        &self,
        b: &Vector2<f64>,
        r: f64,
        u: &Vector2<f64>,
        n: &Vector2<f64>,
    ) -> f64 {
        let (ub, nb) = (u.dot(b), n.dot(b));
        let (ub_perp, nb_perp) = (u.y * b.x - u.x * b.y, n.y * b.x - n.x * b.y);
        self.range_var * ub * nb + r * r * self.bearing_var * ub_perp * nb_perp
    }
}

/// The covariance of a fit (see the module docs), its angle bias and residuals, in one pass over
/// its points and ranges.
pub(crate) fn fit_statistics(
    fit: &LineFit,
    points: &[Vector2<f64>],
    ranges: &[f64],
    beams: &[Vector2<f64>],
    noise: &BeamNoise,
) -> FitStatistics {
    let (mut s0, mut s1, mut s2, mut t2, mut e2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut bias, mut chi2, mut along_var, mut along_var_v) = (0.0, 0.0, 0.0, 0.0);
    for ((q, &r), b) in points.iter().zip(ranges).zip(beams) {
        let d = q - fit.centroid;
        let t = d.dot(&fit.direction);
        let e = d.dot(&fit.normal);
        let v = noise.across_variance(b, r, &fit.normal);
        bias += noise.along_across_covariance(b, r, &fit.direction, &fit.normal);
        let a = noise.across_variance(b, r, &fit.direction);
        along_var += a;
        along_var_v += a * v;
        chi2 += e * e / v;
        s0 += v;
        s1 += t * v;
        s2 += t * t * v;
        t2 += t * t;
        e2 += e * e;
    }
    let n = points.len() as f64;
    // The measured coordinates carry the points' errors along the line: E[Σ t̂²] exceeds the
    // true Σ t² by (1 − 1/n) Σ σ²_along, and likewise Σ t̂² v; remove that (it matters for
    // short segments seen at a slant), keeping at least half of the measured spread.
    let shrink = 1.0 - 1.0 / n;
    let t2 = (t2 - shrink * along_var).max(0.5 * t2);
    let s2 = (s2 - shrink * along_var_v).max(0.5 * s2);
    let c01 = s1 / (n * t2);
    let cov_at_centroid = Matrix2::new(s0 / (n * n), c01, c01, s2 / (t2 * t2));
    FitStatistics {
        cov_at_centroid,
        rms: (e2 / n).sqrt(),
        angle_bias: bias * (1.0 - 1.0 / n) / t2,
        residual_chi2: chi2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moments(points: &[Vector2<f64>], origin: &Vector2<f64>) -> Moments {
        points.iter().fold(Moments::default(), |m, p| m.add(&Moments::of_point(&(p - origin))))
    }

    #[test]
    fn fits_lines_at_every_angle_without_special_cases() {
        for deg in [0.0, 30.0, 45.0, 90.0, 135.0, 180.0, -90.0, 89.999] {
            let a = f64::to_radians(deg);
            let dir = Vector2::new(a.cos(), a.sin());
            let base = Vector2::new(3.0, -1.0);
            let pts: Vec<_> = (0..10).map(|i| base + dir * (i as f64 * 0.1)).collect();
            let fit = LineFit::from_moments(&moments(&pts, &pts[0]), &pts[0]).expect("fit");
            let fit = fit.oriented(&dir);
            assert!((fit.direction - dir).norm() < 1e-9, "{deg}: {:?}", fit.direction);
            assert!(fit.across < 1e-12);
            assert!((fit.centroid - (base + dir * 0.45)).norm() < 1e-12);
            for p in &pts {
                assert!(fit.offset_of(p).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn one_point_or_coincident_points_give_no_line() {
        let p = Vector2::new(1.0, 2.0);
        assert!(LineFit::from_moments(&moments(&[p], &p), &p).is_none());
        assert!(LineFit::from_moments(&moments(&[p, p, p], &p), &p).is_none());
        let m = moments(&[p, p + Vector2::new(0.1, 0.0)], &p);
        assert!(LineFit::from_moments(&m, &p).is_some());
        // Removing a point gives the sums of the rest.
        let q = p + Vector2::new(0.1, 0.0);
        let r = moments(&[p, q], &p).sub(&Moments::of_point(&(q - p)));
        assert!((r.n - 1.0).abs() < 1e-12 && r.sx.abs() < 1e-12);
    }

    /// `P_C` against a numerical Jacobian of the whole fit (centroid-frame offset and angle)
    /// with respect to every range and bearing.
    #[test]
    fn covariance_matches_finite_differences_of_the_fit() {
        let noise = BeamNoise { range_var: 0.01f64.powi(2), bearing_var: 0.003f64.powi(2) };
        // A wall x cos α + y sin α = ρ seen from the origin, with small deterministic noise.
        let (alpha, rho) = (0.4f64, 3.0);
        let bearings: Vec<f64> = (0..25).map(|i| -0.2 + 0.03 * i as f64).collect();
        let ranges: Vec<f64> = bearings
            .iter()
            .enumerate()
            .map(|(i, b)| rho / (b - alpha).cos() + 0.004 * ((i * 7 % 5) as f64 - 2.0))
            .collect();
        let points = |rs: &[f64], bs: &[f64]| -> Vec<Vector2<f64>> {
            rs.iter().zip(bs).map(|(r, b)| Vector2::new(r * b.cos(), r * b.sin())).collect()
        };
        let fit_of = |pts: &[Vector2<f64>]| {
            LineFit::from_moments(&moments(pts, &pts[0]), &pts[0])
                .expect("fit")
                .oriented(&(pts[pts.len() - 1] - pts[0]))
        };
        let pts = points(&ranges, &bearings);
        let fit = fit_of(&pts);
        let dirs: Vec<Vector2<f64>> = pts.iter().zip(&ranges).map(|(p, r)| p / *r).collect();
        let stats = fit_statistics(&fit, &pts, &ranges, &dirs, &noise);
        // (dy, dθ) of a perturbed fit relative to the nominal centroid frame.
        let perturbation = |other: &LineFit| {
            let dtheta = segslam_geometry::angle_diff(other.angle(), fit.angle());
            // The perturbed line's offset at the nominal centroid, along the nominal normal.
            let dy = -other.offset_of(&fit.centroid) / dtheta.cos();
            Vector2::new(dy, dtheta)
        };
        let h = 1e-7;
        let mut cov = Matrix2::zeros();
        for i in 0..ranges.len() {
            for (which, var) in [(0, noise.range_var), (1, noise.bearing_var)] {
                let (mut rp, mut bp, mut rm, mut bm) =
                    (ranges.clone(), bearings.clone(), ranges.clone(), bearings.clone());
                if which == 0 {
                    rp[i] += h;
                    rm[i] -= h;
                } else {
                    bp[i] += h;
                    bm[i] -= h;
                }
                let jp = perturbation(&fit_of(&points(&rp, &bp)));
                let jm = perturbation(&fit_of(&points(&rm, &bm)));
                let j = (jp - jm) / (2.0 * h);
                cov += j * j.transpose() * var;
            }
        }
        let rel = (stats.cov_at_centroid - cov).norm() / cov.norm();
        assert!(rel < 2e-3, "analytic {} vs numeric {cov} (rel {rel:e})", stats.cov_at_centroid);
    }

    /// Monte Carlo: range-only noise on a wall seen at a 25° incidence biases the TLS angle by
    /// what `angle_bias` predicts; subtracting it leaves no bias.
    #[test]
    fn angle_bias_correction_removes_the_slant_bias() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let noise = BeamNoise { range_var: 0.01f64.powi(2), bearing_var: 0.0 };
        // The wall x = 1, seen from the origin between bearings 55° and 70°.
        let bearings: Vec<f64> =
            (0..=150).map(|i| f64::to_radians(55.0 + 0.1 * i as f64)).collect();
        let truth: Vec<f64> = bearings.iter().map(|b| 1.0 / b.cos()).collect();
        let true_angle = std::f64::consts::FRAC_PI_2;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let trials = 4000;
        let (mut raw, mut corrected, mut predicted, mut sigma) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..trials {
            let ranges: Vec<f64> = truth
                .iter()
                .map(|r| r + 0.01 * Distribution::<f64>::sample(&StandardNormal, &mut rng))
                .collect();
            let pts: Vec<Vector2<f64>> = ranges
                .iter()
                .zip(&bearings)
                .map(|(r, b)| Vector2::new(r * b.cos(), r * b.sin()))
                .collect();
            let fit = LineFit::from_moments(&moments(&pts, &pts[0]), &pts[0])
                .expect("fit")
                .oriented(&(pts[pts.len() - 1] - pts[0]));
            let dirs: Vec<Vector2<f64>> = pts.iter().zip(&ranges).map(|(p, r)| p / *r).collect();
            let stats = fit_statistics(&fit, &pts, &ranges, &dirs, &noise);
            raw += segslam_geometry::angle_diff(fit.angle(), true_angle);
            corrected +=
                segslam_geometry::angle_diff(fit.rotated(-stats.angle_bias).angle(), true_angle);
            predicted += stats.angle_bias;
            sigma += stats.cov_at_centroid[(1, 1)].sqrt();
        }
        let n = trials as f64;
        let (raw, corrected, predicted, sigma) = (raw / n, corrected / n, predicted / n, sigma / n);
        let se = sigma / n.sqrt();
        assert!(raw.abs() > 8.0 * se, "no bias to correct? raw {raw:e}, se {se:e}");
        assert!((raw - predicted).abs() < 4.0 * se, "raw {raw:e} vs predicted {predicted:e}");
        assert!(corrected.abs() < 4.0 * se, "corrected {corrected:e}, se {se:e}");
    }
}
