//! Input checks and covariance conversions that every estimator needs, public so that an
//! estimator written outside this crate checks its inputs the way the built-in ones do
//! (the [`Estimator`](crate::Estimator) contract: bad input is an [`EstimatorError`], never
//! a panic, and a rejected input leaves the state unchanged).
//!
//! ```
//! use segslam_estimators::checks::{check_increment, check_psd};
//! use segslam_geometry::{nalgebra::Matrix3, Pose2};
//!
//! let q = Matrix3::from_diagonal_element(1e-4);
//! assert!(check_increment(&Pose2::new(0.1, 0.0, 0.0), &q).is_ok());
//! let negative = Matrix3::from_diagonal(&[1e-4, -1e-4, 1e-4].into());
//! assert!(check_psd(&negative, "odometry covariance Q").is_err());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use nalgebra::{Matrix3, SymmetricEigen};
use segslam_geometry::{Gaussian, Observation, Pose2};

use crate::EstimatorError;

/// Tolerance of the symmetry and positive semi-definiteness checks of small input matrices,
/// relative to their largest entry.
pub const PSD_TOLERANCE: f64 = 1e-9;

/// Checks that `m` is finite, symmetric and positive semi-definite (within
/// [`PSD_TOLERANCE`] of its largest entry).
///
/// # Errors
/// [`EstimatorError::NonFinite`] or [`EstimatorError::NotPositiveDefinite`], naming `what`.
pub fn check_psd(m: &Matrix3<f64>, what: &'static str) -> Result<(), EstimatorError> {
    if let Some(v) = m.iter().find(|v| !v.is_finite()) {
        return Err(EstimatorError::NonFinite { what, value: *v });
    }
    let scale = m.amax().max(f64::MIN_POSITIVE);
    if (m - m.transpose()).amax() > PSD_TOLERANCE * scale {
        return Err(EstimatorError::NotPositiveDefinite { what, why: "not symmetric".into() });
    }
    let min_eig = SymmetricEigen::new(*m).eigenvalues.min();
    if min_eig < -PSD_TOLERANCE * scale {
        return Err(EstimatorError::NotPositiveDefinite {
            what,
            why: format!("smallest eigenvalue {min_eig:e} < 0"),
        });
    }
    Ok(())
}

/// Checks an odometry increment (finite) and its covariance (finite, symmetric PSD).
///
/// # Errors
/// As [`check_psd`], and [`EstimatorError::NonFinite`] for a non-finite component.
pub fn check_increment(increment: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError> {
    for (what, value) in [
        ("odometry increment x", increment.x),
        ("odometry increment y", increment.y),
        ("odometry increment theta", increment.theta),
    ] {
        if !value.is_finite() {
            return Err(EstimatorError::NonFinite { what, value });
        }
    }
    check_psd(q, "odometry covariance Q")
}

/// Checks one observation: a finite pose, and a finite symmetric PSD covariance whose
/// padding (the entries outside the kind's `dof x dof` block) is zero.
///
/// # Errors
/// [`EstimatorError::NonFinite`] or [`EstimatorError::NotPositiveDefinite`].
pub fn check_observation(obs: &Observation) -> Result<(), EstimatorError> {
    let p = &obs.robot_from_feature;
    for (what, value) in
        [("observation x", p.x), ("observation y", p.y), ("observation theta", p.theta)]
    {
        if !value.is_finite() {
            return Err(EstimatorError::NonFinite { what, value });
        }
    }
    let dof = obs.dof();
    let mut block = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            if i < dof && j < dof {
                block[(i, j)] = obs.cov[(i, j)];
            } else if obs.cov[(i, j)] != 0.0 {
                return Err(EstimatorError::NotPositiveDefinite {
                    what: "observation covariance",
                    why: format!("padding entry ({i}, {j}) is not zero for a {:?}", obs.kind),
                });
            }
        }
    }
    check_psd(&block, "observation covariance")
}

/// Checks a robot's initial pose (finite) and covariance (finite, symmetric PSD): what every
/// estimator's constructor does first.
///
/// # Errors
/// [`EstimatorError::NonFinite`] or [`EstimatorError::NotPositiveDefinite`].
pub fn check_initial(initial: &Gaussian<Pose2>) -> Result<(), EstimatorError> {
    if !initial.mean.is_finite() {
        let m = &initial.mean;
        let value = [m.x, m.y, m.theta].into_iter().find(|v| !v.is_finite()).unwrap_or(f64::NAN);
        return Err(EstimatorError::NonFinite { what: "initial robot pose", value });
    }
    check_psd(&initial.cov, "initial robot covariance")
}

/// Converts an additive world-frame covariance of a pose into the covariance of its
/// perturbation (`x = x̂ ⊕ d`): `d ≈ J2⊕{x̂, 0}⁻¹ e`.
#[must_use]
pub fn additive_to_perturbation(pose: &Pose2, cov: &Matrix3<f64>) -> Matrix3<f64> {
    let r = pose.j_compose_wrt_second().transpose();
    symmetrize3(&(r * cov * r.transpose()))
}

/// Converts the covariance of a pose's perturbation into the additive covariance
/// (`e ≈ J2⊕{x̂, 0} d`).
#[must_use]
pub fn perturbation_to_additive(pose: &Pose2, cov: &Matrix3<f64>) -> Matrix3<f64> {
    let r = pose.j_compose_wrt_second();
    symmetrize3(&(r * cov * r.transpose()))
}

/// `(m + mᵀ) / 2`.
#[must_use]
pub fn symmetrize3(m: &Matrix3<f64>) -> Matrix3<f64> {
    0.5 * (m + m.transpose())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_inputs_are_named() {
        let nan = Pose2 { x: 0.0, y: f64::NAN, theta: 0.0 };
        let e = check_initial(&Gaussian { mean: nan, cov: Matrix3::zeros() }).expect_err("nan");
        assert!(e.to_string().contains("initial robot pose"), "{e}");
        let q = Matrix3::new(1e-4, 1e-5, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4);
        let e = check_increment(&Pose2::IDENTITY, &q).expect_err("asymmetric");
        assert!(e.to_string().contains("not symmetric"), "{e}");
        let mut obs = Observation::point(
            &nalgebra::Vector2::new(1.0, 2.0),
            &nalgebra::Matrix2::from_diagonal_element(1e-3),
        )
        .expect("valid");
        assert!(check_observation(&obs).is_ok());
        obs.cov[(2, 2)] = 1.0;
        let e = check_observation(&obs).expect_err("padding");
        assert!(e.to_string().contains("padding entry (2, 2)"), "{e}");
    }

    #[test]
    fn the_two_covariance_forms_are_inverse() {
        let pose = Pose2::new(1.0, -2.0, 2.5);
        let c = Matrix3::new(4e-3, 1e-3, 2e-4, 1e-3, 3e-3, -1e-4, 2e-4, -1e-4, 1e-3);
        let back = perturbation_to_additive(&pose, &additive_to_perturbation(&pose, &c));
        assert!((back - c).amax() < 1e-18, "{back} vs {c}");
    }
}
