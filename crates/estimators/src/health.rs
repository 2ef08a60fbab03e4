//! The health of a covariance matrix: finite, symmetric, positive semi-definite.
//!
//! A run reports it at its end ("never continue silently after losing positive
//! semi-definiteness"): [`Estimator::covariance_health`](crate::Estimator::covariance_health)
//! gives it for an estimator's whole state. Every EKF of this crate checks its **full joint
//! covariance** ([`CovarianceHealth::of`]); an estimator that keeps no joint covariance
//! gets, by the trait's default, the check of the diagonal blocks visible through the trait
//! ([`CovarianceHealth::of_diagonal_blocks`]: the robot's `3 x 3` and every feature's
//! marginal). A joint covariance can be indefinite with every diagonal block positive
//! definite, so that fallback is necessary, not sufficient; [`CovarianceHealth::full_matrix`]
//! says which was checked.
//!
//! One tolerance for both: [`CovarianceHealth::TOLERANCE`], relative to the scale of the
//! matrix (or block) checked, `max(|λ_max|, max |P_ij|)`.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self, ComputeEigenvectors};
use faer::{MatRef, Par};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::{Estimator, EstimatorError};

/// Symmetry, definiteness and finiteness of a covariance matrix `P` (`n x n`), or of the
/// diagonal blocks of one (see the module docs).
///
/// Computed by [`CovarianceHealth::of`]: one pass for the entries and a symmetric eigenvalue
/// decomposition of the lower triangle (faer, sequential: the same input gives the same
/// bits), `O(n³)`: about 0.1 s at `n = 1000` in release mode. Meant for the end of a run or
/// every few hundred steps, not every step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CovarianceHealth {
    /// What was checked, in words.
    pub scope: String,
    /// True when the full joint covariance was checked; false for the diagonal blocks only.
    pub full_matrix: bool,
    /// Blocks checked (1 for the full matrix).
    pub blocks: usize,
    /// `n`, the dimension of the state (the sum of the blocks' dimensions).
    pub dim: usize,
    /// Number of entries that are NaN or infinite (the eigenvalues are then NaN).
    pub non_finite: usize,
    /// Every entry finite.
    pub finite: bool,
    /// `max |P_ij|`, the scale of the matrix.
    pub max_abs_entry: f64,
    /// `max |P_ij − P_ji| / max |P_ij|` (0 for an exactly symmetric matrix), the largest over
    /// the blocks.
    pub max_asymmetry: f64,
    /// Symmetric within [`TOLERANCE`](Self::TOLERANCE), and finite.
    pub symmetric: bool,
    /// Smallest diagonal entry (a variance; negative means broken).
    pub min_diagonal: f64,
    /// The smallest eigenvalue found (of the symmetric matrix formed by the lower triangle).
    pub min_eigenvalue: f64,
    /// The largest eigenvalue found.
    pub max_eigenvalue: f64,
    /// The smallest eigenvalue relative to the scale `max(|λ_max|, max |P_ij|)` of the
    /// matrix (or block) where it is: how close to singular (negative: indefinite).
    pub min_eigenvalue_relative: f64,
    /// Where the smallest eigenvalue is (`full covariance`, `robot`, `feature <id>`).
    pub min_eigenvalue_at: String,
    /// Finite, and no eigenvalue below `−TOLERANCE` times its matrix's scale.
    pub positive_semidefinite: bool,
    /// Finite, symmetric and positive semi-definite.
    pub healthy: bool,
}

/// What one matrix (or block) showed.
struct Reading {
    dim: usize,
    non_finite: usize,
    max_abs: f64,
    asym: f64,
    min_diagonal: f64,
    min_eig: f64,
    max_eig: f64,
}

impl Reading {
    fn of(p: MatRef<'_, f64>) -> Self {
        assert_eq!(p.nrows(), p.ncols(), "a covariance is square");
        let n = p.nrows();
        let (mut non_finite, mut max_abs, mut asym) = (0usize, 0.0f64, 0.0f64);
        let mut min_diagonal = f64::INFINITY;
        for j in 0..n {
            for i in 0..n {
                let v = p[(i, j)];
                if v.is_finite() {
                    max_abs = max_abs.max(v.abs());
                    if i > j {
                        let w = p[(j, i)];
                        if w.is_finite() {
                            asym = asym.max((v - w).abs());
                        }
                    }
                } else {
                    non_finite += 1;
                }
            }
            min_diagonal = min_diagonal.min(p[(j, j)]);
        }
        if n == 0 {
            min_diagonal = 0.0;
        }
        let (min_eig, max_eig) = if n == 0 {
            (0.0, 0.0)
        } else if non_finite > 0 {
            (f64::NAN, f64::NAN)
        } else {
            eigen_range(p)
        };
        Self { dim: n, non_finite, max_abs, asym, min_diagonal, min_eig, max_eig }
    }

    /// `max(|λ_max|, max |P_ij|)`.
    fn scale(&self) -> f64 {
        self.max_eig.abs().max(self.max_abs)
    }

    fn relative_asymmetry(&self) -> f64 {
        if self.max_abs > 0.0 { self.asym / self.max_abs } else { 0.0 }
    }

    /// `λ_min / scale` (0 for a zero or broken matrix).
    fn relative_min(&self) -> f64 {
        let s = self.scale();
        if s > 0.0 && self.min_eig.is_finite() { self.min_eig / s } else { 0.0 }
    }

    fn psd(&self) -> bool {
        self.non_finite == 0 && self.min_eig >= -CovarianceHealth::TOLERANCE * self.scale()
    }
}

impl CovarianceHealth {
    /// Relative tolerance of [`symmetric`](Self::symmetric) and
    /// [`positive_semidefinite`](Self::positive_semidefinite): rounding in an EKF of a few
    /// thousand states stays around `1e-13` of the largest eigenvalue, and perfect
    /// constraints (`R = 0`) make some eigenvalues exactly zero up to that rounding.
    pub const TOLERANCE: f64 = 1e-9;

    /// The health of the full matrix `p` (square).
    ///
    /// # Panics
    /// If `p` is not square.
    #[must_use]
    pub fn of(p: MatRef<'_, f64>) -> Self {
        let r = Reading::of(p);
        let symmetric = r.non_finite == 0 && r.relative_asymmetry() <= Self::TOLERANCE;
        let positive_semidefinite = r.psd();
        Self {
            scope: format!("the full {n}x{n} covariance", n = r.dim),
            full_matrix: true,
            blocks: 1,
            dim: r.dim,
            non_finite: r.non_finite,
            finite: r.non_finite == 0,
            max_abs_entry: r.max_abs,
            max_asymmetry: r.relative_asymmetry(),
            symmetric,
            min_diagonal: r.min_diagonal,
            min_eigenvalue: r.min_eig,
            max_eigenvalue: r.max_eig,
            min_eigenvalue_relative: r.relative_min(),
            min_eigenvalue_at: "full covariance".into(),
            positive_semidefinite,
            healthy: r.non_finite == 0 && symmetric && positive_semidefinite,
        }
    }

    /// The health of a 3x3 covariance (dead reckoning's whole state).
    #[must_use]
    pub fn of_matrix3(m: &Matrix3<f64>) -> Self {
        Self::of(MatRef::from_column_major_slice(m.as_slice(), 3, 3))
    }

    /// The health of the diagonal blocks `(where, dof, block)` (padded `3 x 3`, the first
    /// `dof` rows and columns meaningful): each checked alone, the worst reported.
    #[must_use]
    pub fn of_blocks(blocks: impl IntoIterator<Item = (String, usize, Matrix3<f64>)>) -> Self {
        let mut out = Self {
            scope: String::new(),
            full_matrix: false,
            blocks: 0,
            dim: 0,
            non_finite: 0,
            finite: true,
            max_abs_entry: 0.0,
            max_asymmetry: 0.0,
            symmetric: true,
            min_diagonal: f64::INFINITY,
            min_eigenvalue: 0.0,
            max_eigenvalue: f64::NEG_INFINITY,
            min_eigenvalue_relative: f64::INFINITY,
            min_eigenvalue_at: String::new(),
            positive_semidefinite: true,
            healthy: true,
        };
        for (at, dof, m) in blocks {
            let dof = dof.min(3);
            let sub = m.fixed_view::<3, 3>(0, 0).into_owned();
            let p = MatRef::from_column_major_slice(sub.as_slice(), 3, 3).submatrix(0, 0, dof, dof);
            let r = Reading::of(p);
            out.blocks += 1;
            out.dim += dof;
            out.non_finite += r.non_finite;
            out.max_abs_entry = out.max_abs_entry.max(r.max_abs);
            out.max_asymmetry = out.max_asymmetry.max(r.relative_asymmetry());
            out.min_diagonal = out.min_diagonal.min(r.min_diagonal);
            if r.max_eig.is_finite() {
                out.max_eigenvalue = out.max_eigenvalue.max(r.max_eig);
            }
            out.positive_semidefinite &= r.psd();
            if r.non_finite > 0 {
                out.finite = false;
                out.min_eigenvalue_at = at;
            } else if r.relative_min() < out.min_eigenvalue_relative {
                out.min_eigenvalue_relative = r.relative_min();
                out.min_eigenvalue = r.min_eig;
                if out.finite {
                    out.min_eigenvalue_at = at;
                }
            }
        }
        if !out.min_eigenvalue_relative.is_finite() {
            out.min_eigenvalue_relative = 0.0;
        }
        if !out.min_diagonal.is_finite() {
            out.min_diagonal = 0.0;
        }
        if !out.max_eigenvalue.is_finite() {
            out.max_eigenvalue = 0.0;
        }
        out.symmetric = out.finite && out.max_asymmetry <= Self::TOLERANCE;
        out.positive_semidefinite &= out.finite;
        out.healthy = out.finite && out.symmetric && out.positive_semidefinite;
        out.scope = format!("{} diagonal blocks", out.blocks);
        out
    }

    /// The check of the diagonal blocks visible through the [`Estimator`] trait: the robot's
    /// `3 x 3` and every feature's marginal (the trait's default of
    /// [`Estimator::covariance_health`]; see the module docs for what it does not show).
    #[must_use]
    pub fn of_diagonal_blocks<E: Estimator + ?Sized>(estimator: &E) -> Self {
        let features = estimator.features();
        let blocks = std::iter::once(("robot".to_string(), 3, estimator.robot().cov))
            .chain(features.iter().map(|f| (format!("feature {}", f.id.0), f.kind.dof(), f.cov)));
        let mut h = Self::of_blocks(blocks);
        h.scope = format!(
            "diagonal blocks through the Estimator trait: the robot (3x3) and {} features \
             (marginal covariances); the joint covariance is not visible through the trait",
            features.len()
        );
        h
    }

    /// [`Estimator::covariance_health`] of `estimator`, its scope naming the estimator.
    #[must_use]
    pub fn of_estimator(estimator: &dyn Estimator) -> Self {
        let mut h = estimator.covariance_health();
        if h.full_matrix {
            h.scope =
                format!("the full {n}x{n} joint covariance of `{}`", estimator.name(), n = h.dim);
        }
        h
    }

    /// `min_eigenvalue / max_eigenvalue` of the full matrix (0 for a zero matrix): how close
    /// to singular.
    #[must_use]
    pub fn relative_min_eigenvalue(&self) -> f64 {
        self.min_eigenvalue_relative
    }

    /// Symmetric within [`TOLERANCE`](Self::TOLERANCE) and finite.
    #[must_use]
    pub fn is_symmetric(&self) -> bool {
        self.symmetric
    }

    /// Finite, and no eigenvalue below `−TOLERANCE · max(|λ_max|, max |P_ij|)`.
    #[must_use]
    pub fn is_positive_semidefinite(&self) -> bool {
        self.positive_semidefinite
    }

    /// Symmetric and positive semi-definite.
    #[must_use]
    pub fn is_healthy(&self) -> bool {
        self.healthy
    }

    /// `Ok` when [`is_healthy`](Self::is_healthy).
    ///
    /// # Errors
    /// [`EstimatorError::NotPositiveDefinite`] for the state covariance, saying what is
    /// wrong (non-finite entries, asymmetry, or the negative eigenvalue).
    pub fn check(&self) -> Result<(), EstimatorError> {
        let what = "state covariance P";
        if self.non_finite > 0 {
            return Err(EstimatorError::NotPositiveDefinite {
                what,
                why: format!(
                    "{} non-finite entries ({}, at {})",
                    self.non_finite, self.scope, self.min_eigenvalue_at
                ),
            });
        }
        if !self.symmetric {
            return Err(EstimatorError::NotPositiveDefinite {
                what,
                why: format!("relative asymmetry {:e} ({})", self.max_asymmetry, self.scope),
            });
        }
        if !self.positive_semidefinite {
            return Err(EstimatorError::NotPositiveDefinite {
                what,
                why: format!(
                    "smallest eigenvalue {:e} at {} (largest {:e}, dimension {})",
                    self.min_eigenvalue, self.min_eigenvalue_at, self.max_eigenvalue, self.dim
                ),
            });
        }
        Ok(())
    }
}

/// Smallest and largest eigenvalue of the lower triangle's symmetric matrix, sequentially.
fn eigen_range(p: MatRef<'_, f64>) -> (f64, f64) {
    let n = p.nrows();
    let mut s = Diag::<f64>::zeros(n);
    let par = Par::Seq;
    let scratch =
        evd::self_adjoint_evd_scratch::<f64>(n, ComputeEigenvectors::No, par, Default::default());
    let mut buffer = MemBuffer::new(scratch);
    let result = evd::self_adjoint_evd(
        p,
        s.as_mut(),
        None,
        par,
        MemStack::new(&mut buffer),
        Default::default(),
    );
    if result.is_err() {
        return (f64::NAN, f64::NAN);
    }
    let values = s.column_vector();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..n {
        lo = lo.min(values[i]);
        hi = hi.max(values[i]);
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn a_healthy_matrix() {
        let p = Mat::from_fn(4, 4, |i, j| if i == j { 1.0 + i as f64 } else { 0.1 });
        let h = CovarianceHealth::of(p.as_ref());
        assert!(h.is_healthy(), "{h:?}");
        assert_eq!(h.dim, 4);
        assert!(h.max_asymmetry.abs() < 1e-300);
        assert!(h.min_eigenvalue > 0.8 && h.max_eigenvalue < 4.5);
        assert!(h.check().is_ok());
    }

    #[test]
    fn a_negative_eigenvalue_is_found_even_with_a_positive_diagonal() {
        // [[1, 2], [2, 1]] has eigenvalues 3 and −1.
        let p = Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 2.0 });
        let h = CovarianceHealth::of(p.as_ref());
        assert!(h.min_diagonal > 0.0);
        assert!((h.min_eigenvalue + 1.0).abs() < 1e-12 && (h.max_eigenvalue - 3.0).abs() < 1e-12);
        assert!(!h.is_positive_semidefinite() && h.is_symmetric());
        assert!(matches!(h.check(), Err(EstimatorError::NotPositiveDefinite { .. })));
    }

    #[test]
    fn asymmetry_and_non_finite_entries_are_reported() {
        let mut p = Mat::<f64>::identity(3, 3);
        p[(2, 0)] = 1e-3;
        let h = CovarianceHealth::of(p.as_ref());
        assert!((h.max_asymmetry - 1e-3).abs() < 1e-15 && !h.is_symmetric());
        p[(1, 1)] = f64::NAN;
        let h = CovarianceHealth::of(p.as_ref());
        assert_eq!(h.non_finite, 1);
        assert!(h.min_eigenvalue.is_nan() && !h.is_healthy() && !h.finite);
        let e = h.check().expect_err("broken");
        assert!(e.to_string().contains("non-finite"), "{e}");
    }

    #[test]
    fn a_singular_psd_matrix_is_healthy() {
        // Rank one, with rounding: what a perfect constraint leaves.
        let v = [1.0, -2.0, 0.5, 3.0];
        let p = Mat::from_fn(4, 4, |i, j| v[i] * v[j]);
        let h = CovarianceHealth::of(p.as_ref());
        assert!(h.is_healthy(), "{h:?}");
        assert!(h.relative_min_eigenvalue().abs() < 1e-14);
        let empty = CovarianceHealth::of(Mat::<f64>::zeros(0, 0).as_ref());
        assert!(empty.is_healthy() && empty.dim == 0);
        let m = CovarianceHealth::of_matrix3(&Matrix3::from_diagonal(&[1.0, 2.0, 3.0].into()));
        assert!((m.min_eigenvalue - 1.0).abs() < 1e-12 && (m.max_eigenvalue - 3.0).abs() < 1e-12);
    }

    #[test]
    fn diagonal_blocks_are_checked_one_by_one() {
        let good = Matrix3::from_diagonal(&[1.0, 2.0, 3.0].into());
        let mut point = Matrix3::zeros();
        point[(0, 0)] = 1e-2;
        point[(1, 1)] = 1e-1;
        // The padding of a 2-dof block is not looked at.
        point[(2, 2)] = -5.0;
        let h = CovarianceHealth::of_blocks([
            ("robot".to_string(), 3, good),
            ("feature 0".to_string(), 2, point),
        ]);
        assert!(h.healthy && !h.full_matrix && h.blocks == 2 && h.dim == 5, "{h:?}");
        assert_eq!(h.min_eigenvalue_at, "feature 0");
        assert!((h.min_eigenvalue - 1e-2).abs() < 1e-15);
        let indefinite = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let h = CovarianceHealth::of_blocks([
            ("robot".to_string(), 3, good),
            ("feature 3".to_string(), 3, indefinite),
        ]);
        assert!(!h.healthy && !h.positive_semidefinite && h.symmetric);
        assert_eq!(h.min_eigenvalue_at, "feature 3");
        assert!((h.min_eigenvalue + 1.0).abs() < 1e-12);
        let mut nan = good;
        nan[(1, 1)] = f64::NAN;
        let h = CovarianceHealth::of_blocks([("robot".to_string(), 3, nan)]);
        assert!(!h.finite && !h.healthy && h.min_eigenvalue_at == "robot");
    }
}
