//! The statistics the stages share: chi-square quantiles, the squared normalised distance of a
//! point from a line, the covariance of a line's frame slid along it, and the Mahalanobis
//! distance of two lines.

use nalgebra::{Matrix2, Vector2};

use super::work::{Piece, Work};
use super::{Extractor, MIN_LINE_POINTS};
use crate::fit::LineFit;

/// The covariance of a segment's `(dy, dθ)` after sliding its frame `t` metres along the
/// line: `J P Jᵀ` with `J = FeatureKind::Segment.self_binding((t, 0, 0)) = [[1, t], [0, 1]]`
/// (written out here because the merge test calls it in its inner loop; a unit test checks it
/// against `self_binding`).
#[inline]
pub(super) fn slide(p: &Matrix2<f64>, t: f64) -> Matrix2<f64> {
    let a = p[(0, 0)] + 2.0 * t * p[(0, 1)] + t * t * p[(1, 1)];
    let b = p[(0, 1)] + t * p[(1, 1)];
    Matrix2::new(a, b, b, p[(1, 1)])
}

/// `dᵀ S⁻¹ d` for a 2x2 symmetric positive definite `S`, or `None` if it is not.
pub(super) fn mahalanobis2(d: &Vector2<f64>, s: &Matrix2<f64>) -> Option<f64> {
    let det = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(1, 0)];
    if !(det > 0.0 && s[(0, 0)] > 0.0) {
        return None;
    }
    let q = (s[(1, 1)] * d.x * d.x - 2.0 * s[(0, 1)] * d.x * d.y + s[(0, 0)] * d.y * d.y) / det;
    q.is_finite().then_some(q)
}

impl Extractor {
    /// The `χ²(k)` quantile at the merge confidence, `k < MIN_LINE_POINTS`.
    pub(super) fn merge_quantile(&self, k: usize) -> f64 {
        self.merge_quantiles[k.min(MIN_LINE_POINTS - 1)]
    }

    /// The `χ²(k)` quantile at the straightness confidence.
    pub(super) fn line_quantile(&self, k: usize) -> f64 {
        if let Some(q) = self.line_quantiles.get(k) {
            return *q;
        }
        // Wilson–Hilferty: χ²(k) ≈ k (1 − 2/(9k) + z √(2/(9k)))³.
        let h = 2.0 / (9.0 * k as f64);
        k as f64 * (1.0 - h + self.line_z * h.sqrt()).powi(3)
    }

    /// Whether a point at squared normalised distance `z` (1 dof) from a line is an outlier
    /// of it, at the straightness confidence.
    #[inline]
    pub(super) fn is_outlier(&self, z: f64) -> bool {
        z.is_finite() && z > self.outlier_threshold
    }

    /// The squared normalised distance of point `k` from the line of `piece` (which does not
    /// contain it): `e² / (v + σ²_line(t))`, 1 dof.
    pub(super) fn point_to_line(&self, w: &Work, piece: &Piece, k: usize) -> f64 {
        match piece.fit {
            Some((fit, cov)) => self.point_to(w, &fit, &cov, k),
            None => f64::INFINITY,
        }
    }

    /// `e² / (v + σ²_line(t))` of point `k` against the line `fit` with centroid covariance
    /// `cov`.
    #[inline]
    fn point_to(&self, w: &Work, fit: &LineFit, cov: &Matrix2<f64>, k: usize) -> f64 {
        let q = w.p[k];
        let e = fit.offset_of(&q);
        let var = self.noise.across_variance(&w.b[k], w.r[k], &fit.normal)
            + slide(cov, fit.coordinate_of(&q))[(0, 0)];
        if var > 0.0 { e * e / var } else { f64::INFINITY }
    }

    /// The same against the line of `piece` without point `k` (one of its ends): the fit
    /// without it is O(1) from the running sums; the line covariance is the piece's own (one
    /// point more changes it by a factor near `n / (n − 1)`).
    pub(super) fn point_to_rest(&self, w: &Work, piece: &Piece, k: usize) -> f64 {
        let (s, e) = if k == piece.s { (piece.s + 1, piece.e) } else { (piece.s, piece.e - 1) };
        match (w.fit(s, e), piece.fit) {
            (Some(fit), Some((_, cov))) => self.point_to(w, &fit, &cov, k),
            _ => f64::INFINITY,
        }
    }
}

#[cfg(test)]
mod tests {
    use segslam_geometry::{FeatureKind, Pose2};

    use super::*;

    #[test]
    fn slide_is_the_segment_self_binding() {
        let p = Matrix2::new(2e-4, 3e-5, 3e-5, 1e-5);
        for t in [-2.0, 0.0, 0.7, 5.0] {
            let j = FeatureKind::Segment.self_binding(&Pose2::new(t, 0.0, 0.0)).expect("slide");
            let j = j.fixed_view::<2, 2>(0, 0).into_owned();
            assert!((slide(&p, t) - j * p * j.transpose()).norm() < 1e-18);
        }
    }

    #[test]
    fn mahalanobis_of_a_singular_matrix_is_none() {
        let d = Vector2::new(1.0, 1.0);
        assert!(mahalanobis2(&d, &Matrix2::zeros()).is_none());
        let q = mahalanobis2(&d, &Matrix2::new(2.0, 0.0, 0.0, 0.5)).expect("spd");
        assert!((q - 2.5).abs() < 1e-12);
    }
}
