//! Covariance health at the end of a run: finite, symmetric, positive semi-definite.
//!
//! [`covariance_health`] checks the estimator's **full joint covariance** when the estimator
//! exposes its health ([`Estimator::covariance_health`]: every EKF of segslam-estimators does,
//! with the smallest eigenvalue of the whole matrix). For an estimator that does not, it
//! falls back to the diagonal blocks visible through the trait: the robot's `3 x 3` and every
//! feature's `dof x dof` marginal (the smallest eigenvalue of each, relative to the block's
//! largest entry). A joint covariance can be indefinite with every diagonal block positive
//! definite, so the fallback is necessary, not sufficient; [`CovarianceHealth::full_matrix`]
//! says which was checked.

use nalgebra::{DMatrix, Matrix3, SymmetricEigen};
use segslam_estimators::Estimator;
use serde::{Deserialize, Serialize};

/// Relative tolerance of the symmetry and eigenvalue checks (of the block's largest entry).
pub const HEALTH_TOLERANCE: f64 = 1e-9;

/// The covariance health of an estimator (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CovarianceHealth {
    /// What was checked, in words.
    pub scope: String,
    /// True when the full joint covariance was checked; false for the diagonal blocks only.
    pub full_matrix: bool,
    /// Blocks checked (1 for the full matrix).
    pub blocks: usize,
    /// Every entry finite.
    pub finite: bool,
    /// Largest `|P_ij − P_ji|` relative to the block's largest entry.
    pub max_asymmetry: f64,
    /// Symmetric within [`HEALTH_TOLERANCE`].
    pub symmetric: bool,
    /// The smallest eigenvalue found (absolute).
    pub min_eigenvalue: f64,
    /// The smallest eigenvalue relative to its block's largest entry.
    pub min_eigenvalue_relative: f64,
    /// Where the smallest eigenvalue is (`robot`, `feature <id>`).
    pub min_eigenvalue_at: String,
    /// Positive semi-definite within [`HEALTH_TOLERANCE`].
    pub positive_semidefinite: bool,
    /// Finite, symmetric and positive semi-definite.
    pub healthy: bool,
}

struct Check {
    blocks: usize,
    finite: bool,
    asym: f64,
    min_eig: f64,
    min_rel: f64,
    at: String,
}

impl Check {
    fn new() -> Self {
        Self {
            blocks: 0,
            finite: true,
            asym: 0.0,
            min_eig: f64::INFINITY,
            min_rel: f64::INFINITY,
            at: String::new(),
        }
    }

    fn block(&mut self, m: &DMatrix<f64>, at: impl FnOnce() -> String) {
        self.blocks += 1;
        if m.iter().any(|v| !v.is_finite()) {
            self.finite = false;
            self.at = at();
            return;
        }
        let scale = m.amax().max(f64::MIN_POSITIVE);
        self.asym = self.asym.max((m - m.transpose()).amax() / scale);
        let sym = 0.5 * (m + m.transpose());
        let eig = SymmetricEigen::new(sym).eigenvalues.min();
        if eig / scale < self.min_rel {
            self.min_rel = eig / scale;
            self.min_eig = eig;
            self.at = at();
        }
    }

    fn finish(self, scope: String, full_matrix: bool) -> CovarianceHealth {
        let symmetric = self.asym <= HEALTH_TOLERANCE;
        let min_rel = if self.min_rel.is_finite() { self.min_rel } else { 0.0 };
        let min_eig = if self.min_eig.is_finite() { self.min_eig } else { 0.0 };
        let psd = self.finite && min_rel >= -HEALTH_TOLERANCE;
        CovarianceHealth {
            scope,
            full_matrix,
            blocks: self.blocks,
            finite: self.finite,
            max_asymmetry: self.asym,
            symmetric,
            min_eigenvalue: min_eig,
            min_eigenvalue_relative: min_rel,
            min_eigenvalue_at: self.at,
            positive_semidefinite: psd,
            healthy: self.finite && symmetric && psd,
        }
    }
}

fn dmat3(m: &Matrix3<f64>, dof: usize) -> DMatrix<f64> {
    DMatrix::from_fn(dof, dof, |i, j| m[(i, j)])
}

/// The health of the estimator's full covariance, or of the diagonal blocks when it does not
/// expose it (see the module docs).
#[must_use]
pub fn covariance_health(estimator: &dyn Estimator) -> CovarianceHealth {
    if let Some(h) = estimator.covariance_health() {
        let symmetric = h.is_symmetric();
        let positive_semidefinite = h.is_positive_semidefinite();
        return CovarianceHealth {
            scope: format!(
                "the full {n}x{n} joint covariance of `{}`",
                estimator.name(),
                n = h.dim
            ),
            full_matrix: true,
            blocks: 1,
            finite: h.non_finite == 0,
            max_asymmetry: h.symmetry_error,
            symmetric,
            min_eigenvalue: h.min_eigenvalue,
            min_eigenvalue_relative: h.relative_min_eigenvalue(),
            min_eigenvalue_at: "full covariance".into(),
            positive_semidefinite,
            healthy: h.non_finite == 0 && symmetric && positive_semidefinite,
        };
    }
    diagonal_block_health(estimator)
}

/// Checks the robot's covariance and every feature's marginal covariance only (see the
/// module docs for what this does and does not show).
#[must_use]
pub fn diagonal_block_health(estimator: &dyn Estimator) -> CovarianceHealth {
    let mut check = Check::new();
    check.block(&dmat3(&estimator.robot().cov, 3), || "robot".into());
    let features = estimator.features();
    for f in &features {
        check.block(&dmat3(&f.cov, f.kind.dof()), || format!("feature {}", f.id.0));
    }
    check.finish(
        format!(
            "diagonal blocks through the Estimator trait: the robot (3x3) and {} features \
             (marginal covariances); the joint covariance is not visible through the trait",
            features.len()
        ),
        false,
    )
}

/// Checks a full covariance matrix (for estimators that expose one).
#[must_use]
pub fn matrix_health(p: &DMatrix<f64>) -> CovarianceHealth {
    let mut check = Check::new();
    check.block(p, || "full covariance".into());
    check.finish(format!("the full {}x{} covariance", p.nrows(), p.ncols()), true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_matrix_is_checked_for_symmetry_and_eigenvalues() {
        let good = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 2.0]);
        let h = matrix_health(&good);
        assert!(h.healthy && h.full_matrix && (h.min_eigenvalue - 1.0).abs() < 1e-12, "{h:?}");
        let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        let h = matrix_health(&indefinite);
        assert!(!h.healthy && !h.positive_semidefinite && h.symmetric);
        assert!((h.min_eigenvalue + 1.0).abs() < 1e-12);
        let asymmetric = DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 1.0]);
        assert!(!matrix_health(&asymmetric).symmetric);
        let nan = DMatrix::from_row_slice(2, 2, &[1.0, f64::NAN, 0.0, 1.0]);
        let h = matrix_health(&nan);
        assert!(!h.finite && !h.healthy);
    }
}
