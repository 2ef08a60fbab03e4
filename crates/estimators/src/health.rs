//! The health of a covariance matrix: finite, symmetric, positive semi-definite.
//!
//! A run must report it at its end (issue 7: "never continue silently after losing positive
//! semi-definiteness"); [`Estimator::covariance_health`](crate::Estimator::covariance_health)
//! computes it for an estimator's whole state.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self, ComputeEigenvectors};
use faer::{MatRef, Par};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::EstimatorError;

/// Symmetry, definiteness and finiteness of a covariance matrix `P` (`n x n`).
///
/// Computed by [`CovarianceHealth::of`]: one pass for the entries and a symmetric eigenvalue
/// decomposition of the lower triangle (faer, sequential: the same input gives the same
/// bits), `O(n³)`: about 0.1 s at `n = 1000` in release mode. Meant for the end of a run or
/// every few hundred steps, not every step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CovarianceHealth {
    /// `n`, the dimension of the state.
    pub dim: usize,
    /// Number of entries that are NaN or infinite (the eigenvalues are then NaN).
    pub non_finite: usize,
    /// `max |P_ij|`, the scale of the matrix.
    pub max_abs_entry: f64,
    /// `max |P_ij − P_ji| / max |P_ij|` (0 for an exactly symmetric matrix).
    pub symmetry_error: f64,
    /// Smallest diagonal entry (a variance; negative means broken).
    pub min_diagonal: f64,
    /// Smallest eigenvalue of the symmetric matrix formed by the lower triangle.
    pub min_eigenvalue: f64,
    /// Largest eigenvalue.
    pub max_eigenvalue: f64,
}

impl CovarianceHealth {
    /// Relative tolerance of [`is_symmetric`](Self::is_symmetric) and
    /// [`is_positive_semidefinite`](Self::is_positive_semidefinite): rounding in an EKF of a
    /// few thousand states stays around `1e-13` of the largest eigenvalue, and perfect
    /// constraints (`R = 0`) make some eigenvalues exactly zero up to that rounding.
    pub const TOLERANCE: f64 = 1e-9;

    /// The health of `p` (square).
    ///
    /// # Panics
    /// If `p` is not square.
    #[must_use]
    pub fn of(p: MatRef<'_, f64>) -> Self {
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
        let (min_eigenvalue, max_eigenvalue) = if n == 0 {
            (0.0, 0.0)
        } else if non_finite > 0 {
            (f64::NAN, f64::NAN)
        } else {
            eigen_range(p)
        };
        Self {
            dim: n,
            non_finite,
            max_abs_entry: max_abs,
            symmetry_error: if max_abs > 0.0 { asym / max_abs } else { 0.0 },
            min_diagonal,
            min_eigenvalue,
            max_eigenvalue,
        }
    }

    /// The health of a 3x3 covariance (dead reckoning's state).
    #[must_use]
    pub fn of_matrix3(m: &Matrix3<f64>) -> Self {
        Self::of(MatRef::from_column_major_slice(m.as_slice(), 3, 3))
    }

    /// `min_eigenvalue / max_eigenvalue` (0 for a zero matrix): how close to singular.
    #[must_use]
    pub fn relative_min_eigenvalue(&self) -> f64 {
        if self.max_eigenvalue > 0.0 { self.min_eigenvalue / self.max_eigenvalue } else { 0.0 }
    }

    /// Symmetric within [`TOLERANCE`](Self::TOLERANCE) and finite.
    #[must_use]
    pub fn is_symmetric(&self) -> bool {
        self.non_finite == 0 && self.symmetry_error <= Self::TOLERANCE
    }

    /// Finite, and no eigenvalue below `−TOLERANCE · max(|λ_max|, max |P_ij|)`.
    #[must_use]
    pub fn is_positive_semidefinite(&self) -> bool {
        let scale = self.max_eigenvalue.abs().max(self.max_abs_entry);
        self.non_finite == 0 && self.min_eigenvalue >= -Self::TOLERANCE * scale
    }

    /// Symmetric and positive semi-definite.
    #[must_use]
    pub fn is_healthy(&self) -> bool {
        self.is_symmetric() && self.is_positive_semidefinite()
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
                why: format!("{} non-finite entries of {}", self.non_finite, self.dim.pow(2)),
            });
        }
        if !self.is_symmetric() {
            return Err(EstimatorError::NotPositiveDefinite {
                what,
                why: format!("relative asymmetry {:e}", self.symmetry_error),
            });
        }
        if !self.is_positive_semidefinite() {
            return Err(EstimatorError::NotPositiveDefinite {
                what,
                why: format!(
                    "smallest eigenvalue {:e} (largest {:e}, dimension {})",
                    self.min_eigenvalue, self.max_eigenvalue, self.dim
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
        assert!(h.symmetry_error.abs() < 1e-300);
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
        assert!((h.symmetry_error - 1e-3).abs() < 1e-15 && !h.is_symmetric());
        p[(1, 1)] = f64::NAN;
        let h = CovarianceHealth::of(p.as_ref());
        assert_eq!(h.non_finite, 1);
        assert!(h.min_eigenvalue.is_nan() && !h.is_healthy());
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
}
