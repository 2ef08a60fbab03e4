//! Gaussian beliefs over small spaces, their first-order propagation through `⊕` and `⊖`, the
//! Mahalanobis distance and chi-square quantiles.

use nalgebra::{Cholesky, Matrix3, SMatrix, SVector};
use statrs::distribution::{ChiSquared, ContinuousCDF};

use crate::{GeometryError, Pose2, wrap_angle};

/// A space a [`Gaussian`] can live on: its tangent vector and covariance types, and the
/// difference of two points (angles wrapped).
pub trait GaussianSpace: Copy {
    /// Tangent (difference) vector.
    type Tangent: Copy;
    /// Covariance matrix of a tangent vector.
    type Cov: Copy;
    /// `self − other`, angles wrapped where there are angles.
    fn residual(&self, other: &Self) -> Self::Tangent;
    /// `rᵀ C⁻¹ r`, by a Cholesky solve.
    ///
    /// # Errors
    /// [`GeometryError::NotPositiveDefinite`] if `C` is not positive definite.
    fn mahalanobis_squared(r: &Self::Tangent, cov: &Self::Cov) -> Result<f64, GeometryError>;
    /// Checks a covariance: finite and symmetric.
    ///
    /// # Errors
    /// [`GeometryError::NonFinite`] or [`GeometryError::NotPositiveDefinite`].
    fn validate(cov: &Self::Cov) -> Result<(), GeometryError>;
}

fn mahalanobis_static<const N: usize>(
    r: &SVector<f64, N>,
    cov: &SMatrix<f64, N, N>,
) -> Result<f64, GeometryError> {
    let chol = Cholesky::new(*cov).ok_or_else(|| GeometryError::NotPositiveDefinite {
        what: "covariance",
        why: "Cholesky factorisation failed".into(),
    })?;
    Ok(r.dot(&chol.solve(r)))
}

fn validate_static<const N: usize>(cov: &SMatrix<f64, N, N>) -> Result<(), GeometryError> {
    for v in cov.iter() {
        if !v.is_finite() {
            return Err(GeometryError::NonFinite { what: "covariance entry", value: *v });
        }
    }
    let scale = cov.amax().max(f64::MIN_POSITIVE);
    if (cov - cov.transpose()).amax() > 1e-9 * scale {
        return Err(GeometryError::NotPositiveDefinite {
            what: "covariance",
            why: "not symmetric".into(),
        });
    }
    Ok(())
}

impl<const N: usize> GaussianSpace for SVector<f64, N> {
    type Tangent = SVector<f64, N>;
    type Cov = SMatrix<f64, N, N>;
    fn residual(&self, other: &Self) -> Self::Tangent {
        self - other
    }
    fn mahalanobis_squared(r: &Self::Tangent, cov: &Self::Cov) -> Result<f64, GeometryError> {
        mahalanobis_static(r, cov)
    }
    fn validate(cov: &Self::Cov) -> Result<(), GeometryError> {
        validate_static(cov)
    }
}

impl GaussianSpace for Pose2 {
    type Tangent = SVector<f64, 3>;
    type Cov = Matrix3<f64>;
    fn residual(&self, other: &Self) -> Self::Tangent {
        SVector::<f64, 3>::new(
            self.x - other.x,
            self.y - other.y,
            wrap_angle(self.theta - other.theta),
        )
    }
    fn mahalanobis_squared(r: &Self::Tangent, cov: &Self::Cov) -> Result<f64, GeometryError> {
        mahalanobis_static(r, cov)
    }
    fn validate(cov: &Self::Cov) -> Result<(), GeometryError> {
        validate_static(cov)
    }
}

/// A Gaussian belief: mean and covariance.
///
/// For [`Pose2`] the covariance is that of the additive error on `(x, y, θ)` (the convention
/// of Smith-Self-Cheeseman's first-order propagation), with the angle difference wrapped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian<T: GaussianSpace> {
    /// Mean.
    pub mean: T,
    /// Covariance.
    pub cov: T::Cov,
}

impl<T: GaussianSpace> Gaussian<T> {
    /// A Gaussian; the covariance must be finite and symmetric (positive semi-definite
    /// covariances, e.g. an exactly known pose, are allowed).
    ///
    /// # Errors
    /// [`GeometryError::NonFinite`] or [`GeometryError::NotPositiveDefinite`].
    pub fn new(mean: T, cov: T::Cov) -> Result<Self, GeometryError> {
        T::validate(&cov)?;
        Ok(Self { mean, cov })
    }

    /// Squared Mahalanobis distance of `x` from the mean.
    ///
    /// # Errors
    /// [`GeometryError::NotPositiveDefinite`] if the covariance is singular.
    pub fn mahalanobis_squared(&self, x: &T) -> Result<f64, GeometryError> {
        T::mahalanobis_squared(&x.residual(&self.mean), &self.cov)
    }

    /// Mahalanobis distance of `x` from the mean.
    ///
    /// # Errors
    /// As [`mahalanobis_squared`](Self::mahalanobis_squared).
    pub fn mahalanobis(&self, x: &T) -> Result<f64, GeometryError> {
        self.mahalanobis_squared(x).map(f64::sqrt)
    }
}

impl Gaussian<Pose2> {
    /// `a ⊕ b` for independent `a = self` and `b`:
    /// `P = J1⊕ P_a J1⊕ᵀ + J2⊕ P_b J2⊕ᵀ`.
    #[must_use]
    pub fn compose(&self, other: &Self) -> Self {
        let j1 = self.mean.j_compose_wrt_first(&other.mean);
        let j2 = self.mean.j_compose_wrt_second();
        let cov = j1 * self.cov * j1.transpose() + j2 * other.cov * j2.transpose();
        Self { mean: self.mean.compose(&other.mean), cov: 0.5 * (cov + cov.transpose()) }
    }

    /// `⊖a`: `P = J⊖ P_a J⊖ᵀ`.
    #[must_use]
    pub fn inverse(&self) -> Self {
        let j = self.mean.j_inverse();
        let cov = j * self.cov * j.transpose();
        Self { mean: self.mean.inverse(), cov: 0.5 * (cov + cov.transpose()) }
    }

    /// `⊖a ⊕ b` for independent `a = self` and `b`.
    #[must_use]
    pub fn between(&self, other: &Self) -> Self {
        let (ja, jb) = self.mean.j_between(&other.mean);
        let cov = ja * self.cov * ja.transpose() + jb * other.cov * jb.transpose();
        Self { mean: self.mean.between(&other.mean), cov: 0.5 * (cov + cov.transpose()) }
    }
}

/// The chi-square quantile: the `x` with `P(χ²_dof ≤ x) = confidence`.
///
/// # Errors
/// [`GeometryError::OutOfRange`] unless `dof > 0` and `0 < confidence < 1`.
pub fn chi2_quantile(dof: f64, confidence: f64) -> Result<f64, GeometryError> {
    if !(dof.is_finite() && dof > 0.0) {
        return Err(GeometryError::OutOfRange {
            what: "chi-square dof",
            value: dof,
            range: "(0, ∞)",
        });
    }
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(GeometryError::OutOfRange {
            what: "chi-square confidence",
            value: confidence,
            range: "(0, 1)",
        });
    }
    let dist = ChiSquared::new(dof).map_err(|_| GeometryError::OutOfRange {
        what: "chi-square dof",
        value: dof,
        range: "(0, ∞)",
    })?;
    Ok(dist.inverse_cdf(confidence))
}

#[cfg(test)]
#[allow(clippy::float_cmp, reason = "exact values are what these tests check")]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn chi2_quantiles_match_tables() {
        // Reference values (R: qchisq).
        let cases = [
            (1.0, 0.95, 3.841_458_820_694_124),
            (2.0, 0.95, 5.991_464_547_107_979),
            (3.0, 0.95, 7.814_727_903_251_178),
            (2.0, 0.99, 9.210_340_371_976_184),
            (3.0, 0.025, 0.215_795_282_623_898_7),
            (150.0, 0.975, 185.800_447_079_464_4),
        ];
        for (dof, p, want) in cases {
            let got = chi2_quantile(dof, p).expect("valid");
            assert!((got - want).abs() < 1e-6 * want.max(1.0), "dof {dof} p {p}: {got} vs {want}");
        }
        assert!(chi2_quantile(0.0, 0.5).is_err());
        assert!(chi2_quantile(2.0, 1.0).is_err());
        assert!(chi2_quantile(2.0, f64::NAN).is_err());
    }

    #[test]
    fn mahalanobis_of_a_vector() {
        let g =
            Gaussian::new(Vector2::new(1.0, 0.0), Matrix2::new(4.0, 0.0, 0.0, 1.0)).expect("valid");
        let d2 = g.mahalanobis_squared(&Vector2::new(3.0, 1.0)).expect("pd");
        assert!((d2 - 2.0).abs() < 1e-12);
        let singular = Gaussian::new(Vector2::new(0.0, 0.0), Matrix2::zeros()).expect("psd ok");
        assert!(singular.mahalanobis(&Vector2::new(1.0, 0.0)).is_err());
        assert!(Gaussian::new(Vector2::new(0.0, 0.0), Matrix2::new(1.0, 0.5, 0.0, 1.0)).is_err());
    }

    #[test]
    fn mahalanobis_of_a_pose_wraps_the_angle() {
        let g = Gaussian::new(Pose2::new(0.0, 0.0, 3.1), Matrix3::identity() * 0.01).expect("ok");
        let d2 = g.mahalanobis_squared(&Pose2::new(0.0, 0.0, -3.1)).expect("pd");
        let dth = 2.0 * std::f64::consts::PI - 6.2;
        assert!((d2 - dth * dth / 0.01).abs() < 1e-9);
    }

    #[test]
    fn compose_with_an_exact_pose_rotates_the_covariance() {
        let a = Gaussian::new(Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2), Matrix3::zeros())
            .expect("ok");
        let b = Gaussian::new(Pose2::IDENTITY, Matrix3::from_diagonal(&[1.0, 0.0, 0.0].into()))
            .expect("ok");
        let c = a.compose(&b);
        // An x-uncertainty in b's frame is a y-uncertainty in the world.
        assert!((c.cov[(1, 1)] - 1.0).abs() < 1e-12 && c.cov[(0, 0)].abs() < 1e-12);
        let back = c.inverse().inverse();
        assert!((back.cov - c.cov).amax() < 1e-12);
    }
}
